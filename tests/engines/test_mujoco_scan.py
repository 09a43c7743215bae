"""The scan on MuJoCo (``shokunin run scan --engine mujoco``): the plate collides as tiles on its
surface, not as its convex hull; handed over into the fingers and held there by friction, its
truth where the grip settled it; a hard contact turns it in the hand; the NBV scan (the camera on
the hand) succeeds; the NBC scans of a CFP and a CLAP plate, whose pads hide the end they hold
(docs/engines.md, the scan on MuJoCo)."""

import io
import json

import mujoco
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
from shokunin.skills.scan import plates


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


def push(cell, workpiece, force: float, duration: float) -> tuple[float, float]:
    """How far (mm, degrees) ``force`` (N) across the plate at its far end for ``duration`` (s)
    moves it in the fingers, 0.5 s after; None if they drop it."""
    body = cell.ids.bodies[workpiece.name]
    before = cell.in_hand(workpiece.name)
    tip = cell.tcp_pose().act(workpiece.truth[np.argmax(np.linalg.norm(workpiece.truth, axis=1))])
    across = cell.tcp_pose().rotation[:, 0] * force
    lever = tip - cell.data.xipos[body]
    for _ in range(round(duration / cell.model.opt.timestep)):
        cell.data.xfrc_applied[body] = [*across, *np.cross(lever, across)]
        cell.step()
    cell.data.xfrc_applied[body] = 0.0
    for _ in range(250):
        cell.step()
    return off(before, cell.in_hand(workpiece.name)) if cell.held() == workpiece.name else None


def test_a_thin_plate_collides_as_its_surface_not_its_hull():
    """Its tiles cover the mid-surface; the middle of a bent plate's chord, inside its hull, is
    in none of them; its mesh is drawn and collides with nothing."""
    cell, workpiece = held_plate()
    model = cell.model
    geoms = np.flatnonzero(model.geom_bodyid == cell.ids.bodies[workpiece.name])
    mesh, tiles = geoms[model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_MESH], geoms[model.geom_group[geoms] == 3]
    assert len(mesh) == 1 and model.geom_contype[mesh[0]] == model.geom_conaffinity[mesh[0]] == 0
    plate = plates.part("cfp:1")
    surface = np.asarray(plate.midsurface.vertices)
    chord = surface[[np.argmin(surface[:, 0]), np.argmax(surface[:, 0])]].mean(axis=0)

    def inside(points):
        found = np.zeros(len(points), dtype=bool)
        for tile in tiles:
            rotation = np.empty(9)
            mujoco.mju_quat2Mat(rotation, model.geom_quat[tile])
            local = (points - model.geom_pos[tile]) @ rotation.reshape(3, 3)
            found |= np.all(np.abs(local) <= model.geom_size[tile] + 1e-6, axis=1)
        return found

    assert inside(surface).all()
    assert not inside(chord[None])[0]


def test_the_plate_handed_over_has_its_truth_where_the_grip_settled_it():
    """The pads square the plate between them: turned up to 20° about the tool axis at the grasp, it
    settles off it (cfp:1, seed 0: 10.0°, nearly about the tool axis, 0.5 mm), and its truth moves with it."""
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
    assert max(np.array(off(truly.in_hand, cell.in_hand(workpiece.name))) / [0.1, 0.1]) < 1.0


def test_a_hard_contact_turns_the_plate_in_the_fingers():
    """Held by friction, not fixed: 4.5 N across it at its far end for 0.2 s (0.57 N·m about the
    pads) leaves it where it was (cfp:1: 0.04°); a 6 N knock for 20 ms turns it in the hand (9°),
    and it stays held, turned (6 N for 0.2 s drops it)."""
    cell, workpiece = held_plate()
    assert max(np.array(push(cell, workpiece, 4.5, 0.2)) / [0.2, 0.2]) < 1.0
    turned = push(cell, workpiece, 6.0, 0.02)
    assert turned is not None and turned[1] > 5.0


@pytest.mark.slow
def test_nbv_the_arm_carries_the_camera_round_the_plate_on_mujoco(tmp_path):
    """cfp:1, seed 0: 2 captures, coverage 0.986 (native: the same plate and seed, below)."""
    result, events = run_scan(tmp_path, {"mode": "nbv", "plate": "cfp:1"})
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage_sim"] >= 0.95 and figures["views"] >= 2


@pytest.mark.slow
@pytest.mark.parametrize(
    "plate",
    [
        # of plates 0-9 of each kind, 1 CFP and 2 CLAP reach 0.95 on MuJoCo (the pads hide the held
        # end: docs/engines.md); one of each is scanned here, and one that does not
        "cfp:6",  # 4 captures, 0.967
        "clap:9",  # 3 captures, 0.959
        pytest.param(
            "clap:1",
            marks=pytest.mark.xfail(
                strict=True,
                reason="the closed pads hide the end they hold, 11 % of the plate's truth: 0.88 after 10 views "
                "(docs/engines.md)",
            ),
        ),
    ],
)
def test_nbc_a_held_test_plate_is_scanned_to_095_on_mujoco(tmp_path, plate):
    """On the thesis's protocol (stop at 0.95 coverage): what the grip lets the views reach."""
    result, events = run_scan(tmp_path, {"plate": plate, "stop": "coverage"})
    assert result.status == "SUCCESS", result.message
    assert events[-1]["coverage_sim"] >= 0.95
