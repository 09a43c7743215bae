"""The draw tree, unchanged, on MuJoCo on the other shipped surfaces: the box's top and the
sphere cap (a 30 mm circle there: the UR3 reaches no 60 mm one on the cap from its base, on
either engine). Measured (seed 0): coverage 1.0 on both; the trace 0.13 mm (box) and 0.55 mm
(cap) RMS off the goal, against 0.63 mm natively on each (the native pen's tip is a spring
model's point, MuJoCo's a contact on the tip's cone)."""

import io
import json

import pytest

from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree


@pytest.mark.slow
@pytest.mark.parametrize("scene,params", [("box", {}), ("sphere_cap", {"size": 0.03})])
def test_the_draw_tree_draws_on_the_box_and_the_sphere_cap_on_mujoco(tmp_path, scene, params):
    tree = load_tree("draw", {"scene": scene, **params})
    log = tmp_path / "journal.jsonl"
    cell = Cell.for_tree(tree, engine="mujoco")
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240)
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage"] >= 0.95 and figures["trace_rmse_mm"] < 1.0, figures


def test_the_journal_names_the_engine_the_cell_ran_on(tmp_path):
    tree = load_tree("draw", {"scene": "box"})
    for engine in ("native", "mujoco"):
        log = tmp_path / f"{engine}.jsonl"
        cell = Cell.for_tree(tree, engine=engine)
        run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=0.0)
        start = json.loads(log.read_text().splitlines()[0])
        assert start["event"] == "start" and start["engine"] == engine, start
