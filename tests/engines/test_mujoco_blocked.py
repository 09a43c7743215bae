"""The ``blocked`` fault on MuJoCo: a box per such fault, parked under the floor, put where the
native world puts its block when the fault fires (20 mm deep, 40 mm wide, ``height`` above the
surface, right ahead of the tip); the pen runs into it physically and the draw tree reads it on the
wrist. Measured (the circle on the cylinder, blocked at stroke 0 point 40, seed 0, lockstep):
natively blocked at point 41 (across the pen 4.9 N), skip_forward to 46, then the surface lost at
51, skip_forward to 56: coverage 0.874; on MuJoCo blocked at 40 (12.6 N: a rigid
block), skip_forward to 45, lost at 52, skip_forward to 57: coverage 0.832."""

import io
import json

import numpy as np
import pinocchio as pin
import pytest

from shokunin.cell import Cell
from shokunin.drivers.host import check_engine
from shokunin.engines.mujoco import mjcf
from shokunin.engines.mujoco.physics import MujocoCell
from shokunin.faults import load_faults
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene

BLOCKED = "  - {driver: ft, kind: blocked, when: {stroke: 0, point: 40}, height: 0.005}\n"


def test_a_blocked_faults_block_waits_under_the_floor_and_is_put_where_it_is_told():
    scene = load_scene("cylinder")
    cell = MujocoCell(scene, blocks=[0.005, 0.01])
    model, data = cell.model, cell.data
    assert np.allclose(data.mocap_pos[cell.ids.blocks], [mjcf.PARKED] * 2)
    geoms = [cell.geom(f"{mjcf.BLOCK}{k}") for k in range(2)]
    assert np.allclose(model.geom_size[geoms], [[0.01, 0.02, 0.005], [0.01, 0.02, 0.01]])
    pose = pin.SE3(pin.utils.rotate("z", 0.3), np.array([0.4, 0.1, 0.05]))
    cell.place_block(1, pose)
    cell.step()
    assert np.allclose(data.geom_xpos[geoms[1]], pose.translation)
    assert np.allclose(data.geom_xmat[geoms[1]].reshape(3, 3), pose.rotation)
    assert np.allclose(data.geom_xpos[geoms[0]], mjcf.PARKED)


def test_the_blocked_fault_is_allowed_on_mujoco(tmp_path):
    (tmp_path / "faults.yaml").write_text("faults:\n" + BLOCKED)
    assert check_engine(load_scene("cylinder"), "mujoco", load_faults(tmp_path / "faults.yaml")) == "mujoco"


def run_draw(tmp_path, engine: str):
    (tmp_path / "faults.yaml").write_text("faults:\n" + BLOCKED)
    tree = load_tree("draw", {})
    cell = Cell.for_tree(tree, faults=load_faults(tmp_path / "faults.yaml"), rate=None, engine=engine)
    log = tmp_path / "journal.jsonl"
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=300, seed=0)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


def slips(events):
    """The first blocked stroke's last force across the pen (N), and the recoveries: (kind, slip, failed point)."""
    blocked = next(e for e in events if e["event"] == "stroke_force" and (e["slip"] or {}).get("kind") == "blocked")
    recoveries = [(e["kind"], e["slip"], e["failed_point"]) for e in events if e["event"] == "recovery"]
    return blocked["across_n"][-1], recoveries


def estimates(events) -> int:
    return sum(e["event"] == "figure" and e["node"].endswith("EstimateInHand") for e in events)


@pytest.mark.slow
def test_a_pen_runs_into_the_block_on_mujoco_and_the_tree_recovers_as_natively(tmp_path):
    (tmp_path / "native").mkdir()
    (tmp_path / "mujoco").mkdir()
    native, native_events = run_draw(tmp_path / "native", "native")
    result, events = run_draw(tmp_path / "mujoco", "mujoco")
    assert native.status == result.status == "SUCCESS", (native.message, result.message)
    fired = [e for e in events if e["event"] == "fault"]
    assert [(e["driver"], e["kind"]) for e in fired] == [("ft", "blocked")]
    across, recoveries = slips(events)
    native_across, native_recoveries = slips(native_events)
    assert across > 3.0 and native_across > 3.0  # the tree's block: the push across the pen, on the wrist
    expected = [("skip_forward", "blocked"), ("skip_forward", "lost_surface")]  # lost ten points on, on both
    assert [r[:2] for r in recoveries] == [r[:2] for r in native_recoveries] == expected
    assert all(abs(mine[2] - theirs[2]) <= 2 for mine, theirs in zip(recoveries, native_recoveries))
    assert estimates(events) == estimates(native_events) == 1  # a block does not move the pen in the hand
    assert events[-1]["coverage"] >= 0.8 and abs(events[-1]["coverage"] - native_events[-1]["coverage"]) < 0.1
