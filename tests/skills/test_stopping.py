"""The scan's stop rule on the cell's own data: a view's new share, the rule over the last views,
how a rule's stops are judged, its calibration (training plates only, its output what the code
holds), and the rule stopping the skill loop on test plates it never saw, covered, without the
ground truth."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan import pcn, plates, scanning
from shokunin.skills.scan.stopping import RULES, StopRule, judged, new_share, stop_at

SCRIPT = Path(__file__).parents[2] / "scripts" / "calibrate_stop.py"


def calibration_script():
    spec = importlib.util.spec_from_file_location("calibrate_stop", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def sheet(x0: float, x1: float, step: float = 0.0005) -> np.ndarray:
    """Points on a flat sheet, x in [x0, x1], y in [0, 0.02] (m)."""
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(0.0, 0.02, step))
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def test_a_view_s_new_share_is_the_surface_no_view_before_it_saw():
    seen = sheet(0.0, 0.04)
    assert new_share(sheet(0.0, 0.04), np.zeros((0, 3))) == 1.0  # the first view
    assert new_share(sheet(0.0, 0.04) + [0, 0, 0.001], seen) == 0.0  # the other face, 1 mm off: no new surface
    half = new_share(sheet(0.02, 0.06), seen)
    assert 0.40 < half < 0.50  # half of it lies beyond the seen edge, the first 3 mm of that still near it
    assert new_share(sheet(0.1, 0.14), seen) == 1.0
    assert new_share(np.zeros((0, 3)), seen) == 0.0


def test_a_solid_s_other_face_is_new_surface_though_it_lies_2_mm_off():
    """A sheet's faces, 2 mm apart: its underside, seen from below, is new; its top again is not."""
    top = sheet(0.0, 0.04)
    from_above = np.tile([0.0, 0.0, 1.0], (len(top), 1))
    below, above = np.array([0.02, 0.01, -0.5]), np.array([0.02, 0.01, 0.5])
    assert new_share(top - [0, 0, 0.002], top, below, from_above) == 1.0
    assert new_share(top + [0, 0, 0.0003], top, above, from_above) == 0.0
    assert new_share(top - [0, 0, 0.002], top) == 0.0  # a thin plate's: one face seen is its surface seen


def test_the_rule_holds_once_each_of_its_last_views_found_little():
    once, twice = StopRule(0.03, 1), StopRule(0.03, 2)
    assert stop_at([1.0, 0.2, 0.02, 0.01], once) == 3 and stop_at([1.0, 0.2, 0.02, 0.01], twice) == 4
    assert stop_at([1.0, 0.02, 0.2, 0.02], twice) is None and not once.holds([])
    for bad in ({"max_new": 1.5}, {"max_new": -0.1}, {"max_new": 0.1, "views": 0}, {"max_new": 0.1, "views": 1.5}):
        with pytest.raises(ValueError, match="max_new|views"):
            StopRule(**bad)


def test_a_rule_s_stops_are_judged_against_the_oracle_s():
    runs = [
        ([0.5, 0.9, 0.97, 0.99], [1.0, 0.3, 0.02, 0.01]),  # the rule stops at the oracle's view, 3
        ([0.9, 0.92, 0.96, 0.99], [1.0, 0.01, 0.2, 0.01]),  # early, at 2 (0.92): not covered
        ([0.96, 0.99, 0.99], [1.0, 0.1, 0.05]),  # never holds: its last view, 2 past the oracle's
        ([0.5, 0.6], [1.0, 0.5]),  # never reaches the target
    ]
    figures = judged(runs, StopRule(0.03, 1), 0.95)
    assert figures["covered"] == 0.5 and figures["covered_of_reachable"] == round(2 / 3, 4)
    assert figures["captures"] == (3 + 2 + 3 + 2) / 4 and figures["oracle_captures"] == round((3 + 3 + 1) / 3, 3)
    assert figures["beyond_oracle"] == 2.0 and figures["early"] == 1


def test_the_calibration_refuses_test_plates_and_picks_the_cheapest_rule_that_covers():
    script = calibration_script()
    assert script.main(["--split", "test"]) == 2
    assert script.main(["--plates", "0"]) == 2
    assert script.main(["--reuse", "--output", str(SCRIPT.parent / "no_such_output.json")]) == 2
    with pytest.raises(ValueError, match="training plates only"):
        script.record("nbc", "test", 1, None)
    runs = [
        {"split": "train", "coverage": [0.5, 0.96, 0.99], "new": [1.0, 0.01, 0.01]},
        {"split": "train", "coverage": [0.5, 0.9, 0.99], "new": [1.0, 0.02, 0.01]},
    ]
    rule, figures = script.calibrate(runs)
    assert (rule.max_new, rule.views) == (0.01, 1)  # 0.02 stops the second at 0.9; below 0.01, both at their last
    assert figures["covered"] == 1.0 and figures["captures"] == 2.5
    with pytest.raises(ValueError, match="test plate"):
        script.calibrate([*runs, {**runs[0], "split": "test"}])


def test_the_shipped_rules_are_the_calibration_s_output():
    output = json.loads((SCRIPT.parent / "stop_rule.json").read_text())
    for mode, rule in RULES.items():
        assert (rule.max_new, rule.views) == (output[mode]["max_new"], output[mode]["views"])
        runs = [(run["coverage"], run["new"]) for run in output[mode]["runs"]]
        assert all(run["split"] == "train" for run in output[mode]["runs"])
        assert judged(runs, rule, scanning.TARGET) == output[mode]["training"]


EARLY = pytest.mark.xfail(
    strict=True,
    reason="the rule's failure: views 2 and 3 found under 2 % new while the arm's links hid most of the plate "
    "(0.23, 0.36, 0.38); docs/scan.md#stopping-without-the-ground-truth",
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "plate",
    [f"{mode}:{kind}:{index}" for mode in ("nbc", "nbv") for kind in plates.KINDS for index in range(3)],
    ids=str,
)
def test_the_rule_stops_scans_of_unseen_test_plates_covered(plate, request):
    """Test plates 0-2 of each kind, the proposed method: the loop stops where the rule holds,
    never reading the coverage, and the plate is covered (but NBC cfp:2)."""
    if plate == "nbc:cfp:2":
        request.applymarker(EARLY)
    mode, kind, index = plate.split(":")
    torch.set_num_threads(1)
    model, shape = pcn.load(), plates.plate(kind, "test", int(index))
    rng = np.random.default_rng((plates.KINDS.index(kind), int(index)))
    if mode == "nbv":
        run = scanning.scan_nbv(shape, "proposed", model, rng, stop="rule")
    else:
        run = scanning.scan_nbc(scanning.HeldScan(shape, Robot("xarm7")), "proposed", model, rng, stop="rule")
    assert run.rule_stop == len(run.coverage), "ran past its rule"
    assert run.coverage[-1] >= scanning.TARGET, run.coverage
