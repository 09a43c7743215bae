"""Trains the scan workflow's PCN on synthetic curved flat plates (thesis §4.4, Tables 4.1–4.2).

Training pairs come from ``shokunin.skills.scan.plates.training_pair("cfp", "train", shape, view, multi)``:
for every shape and view one single-view and one multi-view pair, the thesis's even mix (Table
4.1). They are generated once and cached in an .npz (``--cache``; the name carries a hash of
plates.py, so a changed generator makes a new cache), and a rerun skips generation.
Adam minimises ``shokunin.skills.scan.pcn.training_loss`` (Chamfer distances and a sliced Wasserstein
term, millimetres), the learning rate cosine-annealed to 1 % over the run. At the end the held-out
"test" shapes are completed, CFP and CLAP, single- and multi-view apart, as in Table 4.2: the
Chamfer distance over all of them and the exact EMD over the first ``--emd-pairs`` of each (an
exact EMD of 2048 points takes seconds).

The weights (``shokunin.skills.scan.pcn.save``) and a JSON beside them (the command, the model's config,
the arguments, the metrics, the wall time) are written to ``--out``. The defaults made the shipped
weights: python scripts/train_pcn.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: busy-waiting threads on a shared CPU cost 20×

import argparse
import hashlib
import json
import math
import shlex
import sys
import time
from contextlib import nullcontext
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import torch

from shokunin.skills.geometry import camera, raycast, transforms
from shokunin.skills.scan import pcn, plates

ROOT = Path(__file__).resolve().parents[1]


def arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", type=int, default=1000, help="training shapes (CFP)")
    parser.add_argument("--views", type=int, default=6, help="views per shape, each a single- and a multi-view pair")
    parser.add_argument("--epochs", type=int, default=5, help="passes over the training pairs")
    parser.add_argument("--batch", type=int, default=16, help="pairs per Adam step")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam's initial learning rate")
    parser.add_argument("--seed", type=int, default=0, help="seeds the initial weights, the batches and the resampling")
    parser.add_argument(
        "--test-shapes", type=int, default=50, help="held-out shapes per kind (one view each, both types)"
    )
    parser.add_argument(
        "--emd-pairs", type=int, default=8, help="test pairs per kind and type whose exact EMD is taken"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--workers", type=int, default=2, help="processes generating pairs")
    parser.add_argument(
        "--cache",
        type=Path,
        default=Path("build/pcn"),
        help="folder for the generated pairs (relative to the repository)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("shokunin/data") / pcn.WEIGHTS,
        help="weights file (relative to the repository)",
    )
    args = parser.parse_args(argv)
    for name in ("shapes", "views", "epochs", "batch", "test_shapes", "threads", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.emd_pairs < 0:
        parser.error("--emd-pairs must be at least 0")
    return args


class Pairs:
    """Partial clouds of varying size (concatenated, with offsets), complete clouds, multi-view flags."""

    def __init__(self, points: np.ndarray, offsets: np.ndarray, complete: np.ndarray, multi: np.ndarray):
        self.points, self.offsets, self.complete, self.multi = points, offsets, complete, multi

    def __len__(self) -> int:
        return len(self.complete)

    def partial(self, i: int) -> np.ndarray:
        return self.points[self.offsets[i] : self.offsets[i + 1]]

    def batch(self, index: np.ndarray, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Partials resampled to the PCN's input size and their complete clouds, (B, 2048, 3) each."""
        partial = np.stack([pcn.prepare(self.partial(i), pcn.POINTS, rng) for i in index])
        return torch.from_numpy(partial), torch.from_numpy(self.complete[index])


def _shape_pairs(job: tuple[str, str, int, int]) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    kind, split, index, views = job
    return [
        (*plates.training_pair(kind, split, index, view, multi), multi)
        for view in range(views)
        for multi in (False, True)
    ]


def dataset(kind: str, split: str, shapes: int, views: int, cache: Path, workers: int) -> Pairs:
    """The pairs of shapes 0 … shapes − 1, from the cache or generated (one shape per job, so that
    a worker builds each plate once for all its views) and cached."""
    generator = [plates, camera, raycast, transforms]  # the modules that make the training clouds
    digest = hashlib.sha256(b"".join(Path(module.__file__).read_bytes() for module in generator))
    source = digest.hexdigest()[:10]  # a changed generator, a new cache
    path = cache / f"{kind}-{split}-{shapes}x{views}-{source}.npz"
    if path.is_file():
        with np.load(path) as stored:
            return Pairs(stored["points"], stored["offsets"], stored["complete"], stored["multi"])
    start = time.perf_counter()
    jobs = [(kind, split, index, views) for index in range(shapes)]
    pairs = []
    with Pool(workers) if workers > 1 else nullcontext() as pool:
        for done, group in enumerate(
            pool.imap(_shape_pairs, jobs, chunksize=8) if pool else map(_shape_pairs, jobs), 1
        ):
            pairs += group
            if done % 200 == 0:
                print(f"  {kind} {split}: {done}/{shapes} shapes, {time.perf_counter() - start:.0f} s", flush=True)
    points = np.concatenate([partial for partial, _, _ in pairs]).astype(np.float32)
    offsets = np.concatenate([[0], np.cumsum([len(partial) for partial, _, _ in pairs])])
    complete = np.stack([full for _, full, _ in pairs]).astype(np.float32)
    multi = np.array([m for _, _, m in pairs])
    cache.mkdir(parents=True, exist_ok=True)
    partial_file = path.with_name(path.stem + ".partial.npz")  # renamed when whole: a killed run leaves no cache
    np.savez(partial_file, points=points, offsets=offsets, complete=complete, multi=multi)
    partial_file.replace(path)
    print(f"generated {len(pairs)} {kind} {split} pairs in {time.perf_counter() - start:.0f} s -> {path}", flush=True)
    return Pairs(points, offsets, complete, multi)


def train(model: pcn.PCN, pairs: Pairs, epochs: int, batch: int, lr: float, rng: np.random.Generator) -> list[float]:
    """Adam over ``epochs`` shuffled passes (a last short batch dropped); the mean loss per epoch, mm."""
    per_epoch = len(pairs) // batch
    if per_epoch < 1:
        raise ValueError(f"{len(pairs)} training pairs fill no batch of {batch}")
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, epochs * per_epoch, eta_min=lr / 100)
    model.train()
    losses = []
    for epoch in range(epochs):
        start, total = time.perf_counter(), 0.0
        order = rng.permutation(len(pairs))
        for step in range(per_epoch):
            partial, complete = pairs.batch(order[step * batch : (step + 1) * batch], rng)
            loss = pcn.training_loss(*model(partial), complete).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += loss.item()
        losses.append(total / per_epoch)
        seconds = time.perf_counter() - start
        print(
            f"epoch {epoch + 1}/{epochs}: loss {losses[-1]:.3f} mm, {seconds:.0f} s "
            f"({seconds / per_epoch:.2f} s/batch)",
            flush=True,
        )
    return losses


def evaluate(model: pcn.PCN, pairs: Pairs, emd_pairs: int, seed: int) -> dict[str, dict]:
    """Chamfer distance (all pairs) and exact EMD (the first ``emd_pairs``) of the fine output, mm,
    single- and multi-view apart; the partials resampled with a fixed seed."""
    model.eval()
    rng = np.random.default_rng(seed)
    metrics = {}
    for name, multi in (("single", False), ("multi", True)):
        index = np.flatnonzero(pairs.multi == multi)
        fine = []
        with torch.no_grad():
            for chunk in np.array_split(index, math.ceil(len(index) / 16)):
                partial, _ = pairs.batch(chunk, rng)
                fine.append(model(partial)[1])
        fine = torch.cat(fine)
        complete = torch.from_numpy(pairs.complete[index])
        emd = [pcn.earth_movers_distance(f.numpy(), c.numpy()) for f, c in zip(fine[:emd_pairs], complete[:emd_pairs])]
        metrics[name] = {
            "pairs": len(index),
            "cd_mm": 1e3 * pcn.chamfer_distance(fine, complete).mean().item(),
            "emd_pairs": len(emd),
            "emd_mm": 1e3 * float(np.mean(emd)) if emd else None,
        }
    return metrics


def main(argv: list[str] | None = None) -> dict:
    args = arguments(argv)
    start = time.perf_counter()
    cache, out = ROOT / args.cache, ROOT / args.out
    pairs = dataset("cfp", "train", args.shapes, args.views, cache, args.workers)
    tests = {kind: dataset(kind, "test", args.test_shapes, 1, cache, args.workers) for kind in plates.KINDS}
    torch.set_num_threads(args.threads)  # after the workers have forked
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    model = pcn.PCN()
    print(f"{len(pairs)} training pairs, {sum(p.numel() for p in model.parameters())} parameters", flush=True)
    losses = train(model, pairs, args.epochs, args.batch, args.lr, rng)
    metrics = {kind: evaluate(model, test, args.emd_pairs, args.seed) for kind, test in tests.items()}
    for kind, by_type in metrics.items():
        for name, m in by_type.items():
            emd = f"EMD {m['emd_mm']:.2f} mm ({m['emd_pairs']} pairs)" if m["emd_pairs"] else "no EMD"
            print(f"test {kind} {name}-view: CD {m['cd_mm']:.2f} mm ({m['pairs']} pairs), {emd}", flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    pcn.save(model, out)
    record = {
        "command": shlex.join(["python", "scripts/train_pcn.py", *(sys.argv[1:] if argv is None else argv)]),
        "config": model.config,
        "arguments": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "train_pairs": len(pairs),
        "epoch_loss_mm": losses,
        "test": metrics,
        "wall_time_s": round(time.perf_counter() - start, 1),
        "torch": torch.__version__,
    }
    out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"saved {out} ({record['wall_time_s']:.0f} s in all)", flush=True)
    return record


if __name__ == "__main__":
    main()
