"""Point Completion Network for held metal plates (thesis §4.4, Table 4.2; PCN by Yuan et al. [131]).

A scanner sees a plate from one side, or from a few; the next-best-view loop needs a guess of the
whole plate to tell which regions are still unseen (§4.5.1). ``PCN`` is that guess, built as the
original network, smaller:

* Encoder (PointNet): a shared MLP on every input point, max-pooled to a global feature that is
  concatenated back onto every point's feature, a second shared MLP, max-pooled again: one
  feature vector for the cloud.
* Coarse decoder: an MLP from that vector to ``coarse`` points (1024), the plate's overall shape.
* Folding refinement: each coarse point is copied ``up_ratio`` times (2 in the thesis's variant),
  each copy tagged with a point of a small 2-D grid (half-size 0.05 in network units), its coarse
  point and the global feature; a shared MLP maps that to an offset added to the coarse point.

No batch norm, as in the thesis's variant. The defaults are the original's widths quartered
(encoder 128-256 | 512-1024, decoder 1024-1024, folding 512-512 there): about 1.0 M parameters
rather than 6.9 M, most of them in the coarse decoder's last layer, which runs once per cloud; the
per-point MLPs, which cost the time, are small enough to train on a 2-core CPU in under 45 minutes
(``scripts/train_pcn.py``).

Clouds are metres in and out. The network itself sees the partial cloud centred on its own
centroid and scaled by ``SCALE`` (a plate of 0.2 m spans about ±1); ``PCN.forward`` does both ways,
so training and ``complete`` share the one normalisation (the 0.05 grid is 5 mm on a plate).

Distances (``chamfer_distance``, ``sliced_wasserstein``, ``earth_movers_distance``) are in the
units of their inputs; ``training_loss``, the training script and Table 4.2 are in millimetres.
The thesis trains on the EMD (eq. 4.1). The exact EMD takes seconds per cloud, and an entropic
(Sinkhorn) approximation is no cheaper without a GPU (geomloss 0.3.1, 1024 against 2048 points,
batch 16: 4–14 s per step for the coarse output alone, against 0.5 s for all the rest). Chamfer
alone leaves points piled up in places and thin in others: after 500 steps of the same training
the test Chamfer distance was 4–6 mm either way, but the EMD 38 mm with Chamfer alone, 19–21 mm
with a sliced Wasserstein term on the coarse output (where PCN has its EMD term) and 7–9 mm with
it on both outputs, for 0.1 s more per step. ``training_loss`` is the last.
"""

from __future__ import annotations

from importlib import resources
from itertools import pairwise
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from torch import nn

POINTS = 2048  # input points per partial cloud
SCALE = 10.0  # 1/m: the network sees (x − centroid) · SCALE, a 0.2 m plate spans about ±1
WEIGHTS = "pcn_plates.pt"  # shipped weights in shokunin/data
TRAIN_COMMAND = "python scripts/train_pcn.py"  # what made the shipped weights (its defaults)


def _mlp(widths: tuple[int, ...]) -> nn.Sequential:
    """Linear layers with ReLU between, none after the last (PCN's), applied to the last axis: on
    (B, N, ·) every point alike, PointNet's shared MLP (its 1 × 1 convolutions)."""
    layers: list[nn.Module] = []
    for a, b in pairwise(widths):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


def _concatenated(layer: nn.Linear, per_point: torch.Tensor, per_cloud: torch.Tensor) -> torch.Tensor:
    """``layer`` on every point's feature concatenated with its cloud's feature, (B, N, ·) and (B, ·).

    The same as concatenating first, but the cloud's part of the product is computed once per cloud
    rather than once per point (the concatenation is the widest tensor in the network otherwise).
    """
    split = per_point.shape[2]
    return (
        nn.functional.linear(per_point, layer.weight[:, :split], layer.bias)
        + nn.functional.linear(per_cloud, layer.weight[:, split:])[:, None, :]
    )


def folding_grid(up_ratio: int, half_size: float) -> torch.Tensor:
    """The ``up_ratio`` 2-D grid points tagged onto each coarse point, ``up_ratio`` × 2.

    The grid has rows × columns = ``up_ratio``, rows the largest divisor not above √up_ratio
    (2 → 1 × 2, 4 → 2 × 2, 16 → 4 × 4), spanning ±``half_size``; a single row or column sits at 0.
    """
    if up_ratio < 1:
        raise ValueError(f"up_ratio must be at least 1, got {up_ratio}")
    rows = max(d for d in range(1, int(np.sqrt(up_ratio)) + 1) if up_ratio % d == 0)
    axis = [torch.linspace(-half_size, half_size, n) if n > 1 else torch.zeros(1) for n in (rows, up_ratio // rows)]
    u, v = torch.meshgrid(*axis, indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1)], dim=1)


class PCN(nn.Module):
    """PCN without batch norm; ``forward`` maps partial clouds (B, N, 3) m to (coarse, fine) m.

    ``encoder`` gives the two shared MLPs' widths: (a, b, c, d) is 3 → a → b, max-pool,
    concatenate (2b), → c → d, max-pool; d is the global feature's width. ``decoder`` is the coarse
    MLP's hidden widths, ``folding`` the folding MLP's.
    """

    def __init__(
        self,
        coarse: int = 1024,
        up_ratio: int = 2,
        grid_half_size: float = 0.05,
        encoder: tuple[int, int, int, int] = (32, 64, 128, 256),
        decoder: tuple[int, ...] = (256, 256),
        folding: tuple[int, ...] = (128, 128),
    ):
        super().__init__()
        if coarse < 1:
            raise ValueError(f"coarse must be at least 1 point, got {coarse}")
        if len(encoder) != 4:
            raise ValueError(f"encoder is four widths (a, b, c, d), got {encoder}")
        self.config = {
            "coarse": int(coarse),
            "up_ratio": int(up_ratio),
            "grid_half_size": float(grid_half_size),
            "encoder": [int(w) for w in encoder],
            "decoder": [int(w) for w in decoder],
            "folding": [int(w) for w in folding],
        }
        a, b, c, d = encoder
        self.coarse = coarse
        self.up_ratio = up_ratio
        self.first = _mlp((3, a, b))
        self.second = _mlp((2 * b, c, d))
        self.decoder = _mlp((d, *decoder, 3 * coarse))
        self.fold = _mlp((2 + 3 + d, *folding, 3))
        self.register_buffer("grid", folding_grid(up_ratio, grid_half_size), persistent=False)

    @property
    def fine(self) -> int:
        """Points in the refined output: coarse × up_ratio."""
        return self.coarse * self.up_ratio

    def forward(self, partial: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(coarse (B, coarse, 3), fine (B, coarse · up_ratio, 3)), metres, in the partial's frame."""
        if partial.ndim != 3 or partial.shape[2] != 3 or partial.shape[1] < 1:
            raise ValueError(f"partial clouds are (B, N, 3) with N ≥ 1, got {tuple(partial.shape)}")
        centre = partial.mean(dim=1, keepdim=True)
        x = (partial - centre) * SCALE
        features = self.first(x)  # B, N, b
        pooled = features.max(dim=1).values
        code = self.second[1:](_concatenated(self.second[0], features, pooled)).max(dim=1).values  # B, d
        batch = code.shape[0]
        coarse = self.decoder(code).reshape(batch, self.coarse, 3)
        seeds = coarse.repeat_interleave(self.up_ratio, dim=1)  # fine point i folds from coarse point i // up_ratio
        grid = self.grid.repeat(self.coarse, 1).expand(batch, -1, -1)
        fine = self.fold[1:](_concatenated(self.fold[0], torch.cat([grid, seeds], dim=2), code)) + seeds
        return coarse / SCALE + centre, fine / SCALE + centre


def _check_pair(a: torch.Tensor, b: torch.Tensor) -> None:
    if a.ndim != 3 or b.ndim != 3 or a.shape[0] != b.shape[0] or a.shape[2] != 3 or b.shape[2] != 3:
        raise ValueError(f"clouds are batches (B, N, 3) and (B, M, 3), got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.shape[1] < 1 or b.shape[1] < 1:
        raise ValueError(f"clouds need at least one point, got {tuple(a.shape)} and {tuple(b.shape)}")


def chamfer_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Chamfer distance per cloud pair, (B,), in the inputs' units; differentiable.

    The mean Euclidean (not squared) distance from each point of ``a`` to its nearest in ``b``,
    and the same from ``b`` to ``a``, averaged: (mean_a min_b ‖a − b‖ + mean_b min_a ‖a − b‖) / 2,
    as PCN reports it. A cloud shifted by d (less than half its point spacing) is at distance d.
    """
    _check_pair(a, b)
    near_b, near_a = _nearest(a, b), _nearest(b, a)
    to_b = (a - torch.gather(b, 1, near_b[..., None].expand(-1, -1, 3))).norm(dim=2)
    to_a = (b - torch.gather(a, 1, near_a[..., None].expand(-1, -1, 3))).norm(dim=2)
    return (to_b.mean(dim=1) + to_a.mean(dim=1)) / 2


def _nearest(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """For each point of ``a`` (B, N, 3) the index of its nearest in ``b`` (B, M, 3), (B, N).

    By k-d tree: on a CPU ten times faster than the dense N × M distances, whose gradient the
    gathered distances reproduce (the minimum's gradient is the nearest point's)."""
    a, b = a.detach().cpu().numpy(), b.detach().cpu().numpy()
    index = np.stack([cKDTree(bi).query(ai, workers=1)[1] for ai, bi in zip(a, b)])
    return torch.from_numpy(index)


def sliced_wasserstein(
    a: torch.Tensor, b: torch.Tensor, projections: int = 32, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Sliced Wasserstein-1 distance per cloud pair, (B,), in the inputs' units; differentiable.

    Both clouds are projected onto ``projections`` random unit directions. On a line the best
    matching of two uniform point sets pairs them in sorted order, so each direction's EMD is
    exact: the mean gap between the sorted projections (the smaller set's repeated when the larger
    holds a whole multiple of its points). The mean over directions is a lower bound of the EMD
    (eq. 4.1), and like it, unlike the Chamfer distance, it counts points piled up in one place
    and missing from another.
    """
    _check_pair(a, b)
    small, large = sorted((a.shape[1], b.shape[1]))
    if large % small:
        raise ValueError(
            f"sliced Wasserstein needs one cloud's size a multiple of the other's, got {small} and {large}"
        )
    directions = torch.randn(3, projections, generator=generator, dtype=a.dtype)
    directions = directions / directions.norm(dim=0)
    pa, pb = (a @ directions).sort(dim=1).values, (b @ directions).sort(dim=1).values
    pa, pb = pa.repeat_interleave(large // a.shape[1], dim=1), pb.repeat_interleave(large // b.shape[1], dim=1)
    return (pa - pb).abs().mean(dim=(1, 2))


def training_loss(coarse: torch.Tensor, fine: torch.Tensor, complete: torch.Tensor) -> torch.Tensor:
    """The training loss per pair, (B,), mm from clouds in metres: for the coarse and for the fine
    output, the Chamfer distance to the complete cloud plus the sliced Wasserstein distance, which
    stands in for the thesis's EMD loss and spreads the points evenly over the plate."""
    return 1e3 * (
        chamfer_distance(coarse, complete)
        + sliced_wasserstein(coarse, complete)
        + chamfer_distance(fine, complete)
        + sliced_wasserstein(fine, complete)
    )


def earth_movers_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Exact EMD (eq. 4.1) of two equal-size clouds, k × 3, in their units: the mean distance of
    the best one-to-one matching (``scipy.optimize.linear_sum_assignment``). For metrics, not a loss."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != 3 or b.shape[1] != 3 or len(a) != len(b) or len(a) < 1:
        raise ValueError(f"EMD takes two clouds of the same size k × 3, k ≥ 1; got {a.shape} and {b.shape}")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def prepare(partial: np.ndarray, points: int = POINTS, rng: np.random.Generator | None = None) -> np.ndarray:
    """A partial cloud resampled to exactly ``points`` × 3 (float32, same frame and units).

    A larger cloud gives a random subset; a smaller one keeps every point and repeats random ones.
    """
    partial = np.asarray(partial)
    if partial.ndim != 2 or partial.shape[1] != 3:
        raise ValueError(f"a partial cloud is k × 3, got shape {partial.shape}")
    if len(partial) == 0:
        raise ValueError("the partial cloud is empty: there is nothing to complete")
    if not np.isfinite(partial).all():
        raise ValueError("the partial cloud has non-finite coordinates")
    if points < 1:
        raise ValueError(f"points must be at least 1, got {points}")
    rng = np.random.default_rng() if rng is None else rng
    k = len(partial)
    if k >= points:
        index = rng.choice(k, points, replace=False)
    else:
        index = np.concatenate([np.arange(k), rng.choice(k, points - k, replace=True)])
    return partial[index].astype(np.float32)


def save(model: PCN, path: str | Path) -> None:
    """Writes the model's weights and constructor config, for ``load``."""
    torch.save({"config": model.config, "state_dict": model.state_dict()}, Path(path))


def weights_path() -> Path:
    """Where the shipped weights lie in the installed package."""
    return Path(str(resources.files("shokunin") / "data" / WEIGHTS))


def load(path: str | Path | None = None) -> PCN:
    """The trained PCN from ``path`` (default: the shipped weights), in eval mode; reads the file only."""
    path = weights_path() if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no PCN weights at {path}; train them with `{TRAIN_COMMAND}`")
    stored = torch.load(path, map_location="cpu", weights_only=True)
    model = PCN(**stored["config"])
    model.load_state_dict(stored["state_dict"])
    return model.eval()


def complete(model: PCN, partial: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """The completed plate, ``model.fine`` × 3 metres in the partial's frame, from a partial cloud
    k × 3 metres. ``prepare`` resamples it to 2048 points (``rng`` defaults to a fixed seed, so the
    same cloud gives the same completion)."""
    points = prepare(partial, POINTS, np.random.default_rng(0) if rng is None else rng)
    with torch.no_grad():
        _, fine = model(torch.from_numpy(points)[None])
    return fine[0].numpy().astype(float)
