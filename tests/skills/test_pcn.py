"""The scan workflow's Point Completion Network (thesis §4.4): output shapes and size, folding
from the right coarse point, metres in and out in the partial's frame; Chamfer distance, exact
EMD and the sliced Wasserstein distance against known answers and the dense gradient;
resampling; a few Adam steps lower the loss; the training script end to end; saved and shipped
weights load without the network."""

import importlib.util
import itertools
import json
import socket
from pathlib import Path

import numpy as np
import pytest
import torch

from shokunin.skills.scan import pcn

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("train_pcn", ROOT / "scripts" / "train_pcn.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def strip(rng: np.random.Generator, points: int = 2048) -> np.ndarray:
    """A bent strip 0.2 m × 10 mm, points × 3 metres, at a random place."""
    s, w = rng.uniform(-0.1, 0.1, points), rng.uniform(-0.005, 0.005, points)
    return np.stack([s, w, 0.3 * s**2], axis=1) + rng.uniform(-0.5, 0.5, 3)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: on a busy 2-core machine two threads wait on each other (20× slower)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def model() -> pcn.PCN:
    torch.manual_seed(0)
    return pcn.PCN().eval()


def test_output_shapes_and_size(model):
    coarse, fine = model(torch.zeros(2, 300, 3) + torch.rand(2, 300, 3) * 0.1)
    assert coarse.shape == (2, 1024, 3) and fine.shape == (2, 2048, 3) and model.fine == 2048
    assert 0.5e6 <= sum(p.numel() for p in model.parameters()) <= 1.1e6  # the original's 6.9 M, quartered widths
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        model(torch.zeros(300, 3))


def test_each_fine_point_folds_from_its_own_coarse_point():
    torch.manual_seed(1)
    model = pcn.PCN()
    with torch.no_grad():
        model.fold[-1].weight.zero_()
        model.fold[-1].bias.zero_()
        coarse, fine = model(torch.rand(2, 500, 3) * 0.1)
    assert torch.equal(fine, coarse.repeat_interleave(2, dim=1))  # no offset: fine 2i, 2i + 1 sit on coarse i
    assert torch.allclose(pcn.folding_grid(2, 0.05), torch.tensor([[0.0, -0.05], [0.0, 0.05]]))
    assert pcn.folding_grid(4, 0.05).abs().eq(0.05).all()  # 2 × 2 corners
    with pytest.raises(ValueError, match="up_ratio"):
        pcn.folding_grid(0, 0.05)


def test_outputs_follow_the_partial_in_metres(model):
    partial = torch.from_numpy(pcn.prepare(strip(np.random.default_rng(2)), rng=np.random.default_rng(0)))[None]
    shift = torch.tensor([0.7, -1.2, 0.4])
    with torch.no_grad():
        coarse, fine = model(partial)
        moved_coarse, moved_fine = model(partial + shift)
    assert torch.allclose(moved_coarse, coarse + shift, atol=1e-5)  # normalised about the partial's own centroid
    assert torch.allclose(moved_fine, fine + shift, atol=1e-5)


def test_chamfer_and_emd_known_answers():
    grid = np.stack(np.meshgrid(*[np.arange(5) * 0.01] * 3), axis=-1).reshape(-1, 3)  # 10 mm spacing
    a = torch.from_numpy(grid)[None]
    shifted = a + torch.tensor([0.0, 0.0, 0.002])  # 2 mm, well under half the spacing
    assert pcn.chamfer_distance(a, a).item() == 0.0
    assert pcn.chamfer_distance(a, shifted).item() == pytest.approx(0.002)  # a distance, not squared; input units
    assert pcn.earth_movers_distance(grid, grid) == 0.0
    assert pcn.earth_movers_distance(grid, shifted[0].numpy()) == pytest.approx(0.002)
    # Both points of b are nearest the same point of a: Chamfer lets them share it, EMD cannot.
    a2, b2 = np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([[0.0, 0, 0], [0.1, 0, 0]])
    assert pcn.chamfer_distance(torch.from_numpy(a2)[None], torch.from_numpy(b2)[None]).item() == pytest.approx(0.25)
    assert pcn.earth_movers_distance(a2, b2) == pytest.approx(0.45)  # ≥ each one-way nearest mean (0.45, 0.05)


def test_sliced_wasserstein_known_answers():
    rng = np.random.default_rng(10)
    a = torch.from_numpy(rng.random((2, 64, 3)))
    shift = torch.tensor([0.0, 0.003, 0.004], dtype=torch.float64)  # 5 mm
    directions = torch.randn(3, 32, generator=torch.Generator().manual_seed(0), dtype=a.dtype)
    expected = (shift @ (directions / directions.norm(dim=0))).abs().mean()  # each direction moves every point alike
    moved = pcn.sliced_wasserstein(a, a + shift, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(moved, expected.expand(2))
    assert pcn.sliced_wasserstein(a, a).abs().max() == 0.0
    assert pcn.sliced_wasserstein(a, torch.cat([a, a.flip(1)], dim=1)).abs().max() < 1e-12  # the same cloud, twice over
    a2, b2 = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]]), torch.tensor([[[0.0, 0, 0], [0.1, 0, 0]]])
    assert 0.0 < pcn.sliced_wasserstein(a2, b2).item() <= pcn.earth_movers_distance(a2[0], b2[0])  # a lower bound
    with pytest.raises(ValueError, match="multiple"):
        pcn.sliced_wasserstein(a[:, :3], a[:, :5])


def test_emd_is_the_best_bijection():
    rng = np.random.default_rng(3)
    a, b = rng.random((6, 3)), rng.random((6, 3))
    brute = min(np.linalg.norm(a - b[list(p)], axis=1).mean() for p in itertools.permutations(range(6)))
    assert pcn.earth_movers_distance(a, b) == pytest.approx(brute)
    with pytest.raises(ValueError, match="same size"):
        pcn.earth_movers_distance(a, b[:5])


def test_chamfer_gradient_is_the_dense_one():
    rng = np.random.default_rng(4)
    a = torch.tensor(rng.random((2, 50, 3)), requires_grad=True)
    b = torch.tensor(rng.random((2, 70, 3)), requires_grad=True)
    pcn.chamfer_distance(a, b).sum().backward()
    a2, b2 = a.detach().clone().requires_grad_(), b.detach().clone().requires_grad_()
    d = torch.cdist(a2, b2)
    ((d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)) / 2).sum().backward()
    assert torch.allclose(a.grad, a2.grad) and torch.allclose(b.grad, b2.grad)
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        pcn.chamfer_distance(a[0], b[0])


def test_prepare_resamples_to_the_input_size():
    rng = np.random.default_rng(5)
    large, small = strip(rng, 5000), strip(rng, 300)
    assert pcn.prepare(large, rng=np.random.default_rng(0)).shape == (2048, 3)
    resampled = pcn.prepare(small, rng=np.random.default_rng(0))
    assert resampled.shape == (2048, 3) and resampled.dtype == np.float32
    assert len(np.unique(resampled, axis=0)) == 300  # every point kept, some repeated
    assert np.array_equal(
        pcn.prepare(large, rng=np.random.default_rng(9)), pcn.prepare(large, rng=np.random.default_rng(9))
    )
    assert pcn.prepare(small[:1], points=4).shape == (4, 3)
    for bad, message in (
        (np.zeros((0, 3)), "empty"),
        (np.zeros((10, 2)), "k × 3"),
        (np.full((5, 3), np.nan), "finite"),
    ):
        with pytest.raises(ValueError, match=message):
            pcn.prepare(bad)


def test_adam_steps_lower_the_loss():
    torch.manual_seed(6)
    rng = np.random.default_rng(6)
    clouds = [strip(rng) for _ in range(2)]
    partial = torch.from_numpy(np.stack([pcn.prepare(c[c[:, 0] < 0.0], points=512, rng=rng) for c in clouds]))
    complete = torch.from_numpy(np.stack(clouds).astype(np.float32))
    model = pcn.PCN()
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(6):
        loss = pcn.training_loss(*model(partial), complete).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]


def test_training_script_end_to_end(tmp_path):
    train_pcn = _script()
    out = tmp_path / "pcn.pt"
    record = train_pcn.main(
        [
            "--shapes",
            "2",
            "--views",
            "1",
            "--epochs",
            "2",
            "--batch",
            "2",
            "--test-shapes",
            "1",
            "--emd-pairs",
            "0",
            "--workers",
            "1",
            "--threads",
            "1",
            "--cache",
            str(tmp_path),
            "--out",
            str(out),
        ]
    )
    assert record["train_pairs"] == 4 and len(record["epoch_loss_mm"]) == 2
    assert set(record["test"]) == {"cfp", "clap"} and record["test"]["cfp"]["multi"]["pairs"] == 1
    assert json.loads(out.with_suffix(".json").read_text())["command"].startswith(
        "python scripts/train_pcn.py --shapes 2"
    )
    assert pcn.load(out).config == pcn.PCN().config
    assert len(list(tmp_path.glob("cfp-train-2x1-*.npz"))) == 1  # cached for a rerun


@pytest.fixture
def offline(monkeypatch):
    """No network: any socket refuses to be made."""

    def refuse(*args, **kwargs):
        raise OSError("the network is unreachable in this test")

    monkeypatch.setattr(socket, "socket", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)


def test_saved_weights_load_offline_and_complete(tmp_path, offline):
    torch.manual_seed(7)
    trained = pcn.PCN(coarse=64, encoder=(8, 16, 16, 32), decoder=(32,), folding=(16,))
    pcn.save(trained, tmp_path / "w.pt")
    loaded = pcn.load(tmp_path / "w.pt")
    assert loaded.config == trained.config and not loaded.training
    partial = strip(np.random.default_rng(8), 700)
    completed = pcn.complete(loaded, partial)
    assert completed.shape == (128, 3) and completed.dtype == np.float64
    assert np.array_equal(completed, pcn.complete(trained.eval(), partial))  # same weights, same resampling
    with pytest.raises(FileNotFoundError, match="train_pcn.py"):
        pcn.load(tmp_path / "missing.pt")


@pytest.mark.skipif(
    not pcn.weights_path().is_file(),
    reason=f"no shipped weights yet: make {pcn.weights_path().name} with `{pcn.TRAIN_COMMAND}`",
)
def test_shipped_weights_complete_a_held_out_plate(offline):
    from shokunin.skills.scan.plates import training_pair

    model = pcn.load()
    partial, truth = training_pair("cfp", "test", 0, 0, False)
    completed = pcn.complete(model, partial)
    assert completed.shape == (2048, 3)
    assert np.linalg.norm(completed.mean(axis=0) - truth.mean(axis=0)) < 0.02  # m: in the partial's (world) frame

    def chamfer(cloud):
        return pcn.chamfer_distance(torch.as_tensor(cloud)[None].float(), torch.from_numpy(truth)[None].float())

    assert chamfer(completed).item() < 0.008  # m; Table 4.2's single-view CFP: 2.62 mm
    with torch.no_grad():
        coarse, fine = model(torch.from_numpy(pcn.prepare(partial, rng=np.random.default_rng(0)))[None])
    offset = (fine - coarse.repeat_interleave(model.up_ratio, dim=1)).norm(dim=2)
    assert offset.median() < 0.02  # m: the folding refines about each coarse point ...
    assert chamfer(fine[0]).item() < chamfer(coarse[0]).item() + 0.001  # ... and does not make the cloud worse
