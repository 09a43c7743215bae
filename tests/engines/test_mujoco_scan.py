"""The scan on MuJoCo (``shokunin run scan --engine mujoco``): the plate handed over into the
fingers and held there by friction, its truth where the grip settled it; a hard contact turns it
in the hand; the NBV scan (the camera on the hand) succeeds; the NBC scans of a CFP and a CLAP
plate, whose pads now hide the end they hold (docs/engines.md, the scan on MuJoCo)."""

import io
import json

import numpy as np
import pinocchio as pin
import pytest

from shokunin.cell import Cell
from shokunin.drivers.workpiece import hand_over, settled
from shokunin.engines.mujoco.physics import MujocoCell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.motion.robot import Robot


def held_plate(plate: str = "cfp:1"):
    scene = load_scene("plate_nbc", None, plate)
    robot = Robot(scene.arm, opening=scene.gripper_opening)
    workpiece = hand_over(scene, robot, 0)
    cell = MujocoCell(scene, robot)
    cell.reset(workpiece.q0)
    cell.hand_over(workpiece.name, workpiece.in_hand)
    return cell, workpiece


def off(a: pin.SE3, b: pin.SE3) -> tuple[float, float]:
    """mm and degrees between two poses."""
    d = a.inverse() * b
    return float(np.linalg.norm(d.translation) * 1e3), float(np.degrees(np.linalg.norm(pin.log3(d.rotation))))


def run_scan(tmp_path, overrides):
    log = tmp_path / "journal.jsonl"
    spec = load_tree("scan", {"output": str(tmp_path / "plate.ply"), **overrides})
    cell = Cell.for_tree(spec, rate=None, engine="mujoco")
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=600, seed=0)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


def test_the_plate_handed_over_has_its_truth_where_the_grip_settled_it():
    """The pads square the plate's convex hull between them: it settles millimetres and degrees
    off the grasp it was handed over at (cfp:1, seed 0: 3.9 mm, 11.6°), and its truth moves with it."""
    cell, workpiece = held_plate()
    assert cell.held() == workpiece.name
    truly = settled(workpiece, cell.in_hand(workpiece.name))
    moved = off(workpiece.in_hand, truly.in_hand)
    assert moved[0] > 1.0 or moved[1] > 2.0  # the nominal grasp is not where it is
    moving = truly.in_hand * workpiece.in_hand.inverse()
    expected = workpiece.truth @ moving.rotation.T + moving.translation
    assert np.allclose(truly.truth, expected)
    for _ in range(500):  # held still for a second, it stays
        cell.step()
    assert max(np.array(off(truly.in_hand, cell.in_hand(workpiece.name))) / [0.5, 0.5]) < 1.0


def test_a_hard_contact_turns_the_plate_in_the_fingers():
    """Held by friction, not fixed: a 3 N push across it at its far end for 0.2 s (0.6 N·m about
    the pads) turns it in the hand (cfp:1: 14°), and it stays held, turned (2 N: 0.2°; 6 N: dropped)."""
    cell, workpiece = held_plate()
    body = cell.ids.bodies[workpiece.name]
    before = cell.in_hand(workpiece.name)
    tip = cell.tcp_pose().act(workpiece.truth[np.argmax(np.linalg.norm(workpiece.truth, axis=1))])
    push = cell.tcp_pose().rotation[:, 0] * 3.0  # across the plate, at its tip
    lever = tip - cell.data.xipos[body]
    for _ in range(100):  # 0.2 s
        cell.data.xfrc_applied[body] = [*push, *np.cross(lever, push)]
        cell.step()
    cell.data.xfrc_applied[body] = 0.0
    for _ in range(250):
        cell.step()
    assert cell.held() == workpiece.name
    assert off(before, cell.in_hand(workpiece.name))[1] > 5.0


@pytest.mark.slow
def test_nbv_the_arm_carries_the_camera_round_the_plate_on_mujoco(tmp_path):
    """cfp:1, seed 0: 2 captures, coverage 0.986 (native: the same plate and seed, below)."""
    result, events = run_scan(tmp_path, {"mode": "nbv", "plate": "cfp:1"})
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage_sim"] >= 0.95 and figures["views"] >= 2


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="the closed pads hide the end they hold (6-13 % of the plate) and the plate moves ~2 mm in the grip "
    "over the run: cfp:1 0.918, clap:1 0.915 after 10 views (docs/engines.md)",
)
@pytest.mark.parametrize("plate", ["cfp:1", "clap:1"])
def test_nbc_a_held_test_plate_is_scanned_to_095_on_mujoco(tmp_path, plate):
    result, events = run_scan(tmp_path, {"plate": plate})
    assert result.status == "SUCCESS", result.message
    assert events[-1]["coverage_sim"] >= 0.95
