"""The bend on MuJoCo (``shokunin run bend --engine mujoco``): the arm, the gripper and the
machine's rollers MuJoCo's, the wire the native model's (its plasticity, springback and drag),
laid in MuJoCo where it lies: seen by MuJoCo's camera where the native ray cast sees it, its width
stopping the fingers; the pentagon bent within 1.5 mm; a roller that stalls twice stops the run as
natively (docs/engines.md, the bend on MuJoCo)."""

import io
import json
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from support import Lockstep

from shokunin.cell import Cell
from shokunin.drivers.host import check_engine
from shokunin.faults import load_faults
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.bend.springback import MEASUREMENT_NOISE
from shokunin.skills.geometry.raycast import raycast

RMSE_GOAL_MM = 1.5
MEASUREMENT_NOISE_DEG = float(np.degrees(MEASUREMENT_NOISE))


@pytest.fixture()
def lockstep():
    cell = Lockstep(scene="bend", engine="mujoco")
    yield cell
    cell.close()


def bend(tmp_path, faults: str = ""):
    """The shipped bend tree on MuJoCo (embedded drivers, lockstep): its result, its journal's
    events and the simulation's true wire."""
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    spec = load_tree("bend", {})
    cell = Cell.for_tree(spec, faults=plan, rate=None, engine="mujoco")
    wire = cell.simulated_world().wire
    log = tmp_path / "journal.jsonl"
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=900)
    return result, [json.loads(line) for line in log.read_text().splitlines()], wire


def figures(events) -> dict:
    return [e for e in events if e["event"] == "result"][-1]


def recoveries(events, kind: str) -> list[dict]:
    return [e for e in events if e["event"] == "recovery" and e["kind"] == kind]


def test_the_camera_sees_the_wire_and_the_rollers_where_the_native_ray_cast_does(lockstep):
    """The wire laid along the rollers' line as for a bend, the bending roller turned 0.5 rad:
    MuJoCo's render and the native ray cast of the true world hit the wire and each roller on
    the same pixels (within a few per cent), at the same depth (the wire's capsules against its
    tube mesh: within 0.3 mm)."""
    host, engine, world = lockstep.host, lockstep.host.engine, lockstep.host.world
    world.place("wire", world.machine * pin.SE3(np.eye(3), np.array([world.wire.bender.radius, -0.2, 0.02])))
    world.roller = 0.5
    lockstep.advance(0.01)
    view = host.camera._renders.submit(engine.view).result()  # in the camera's render thread (EGL)
    meshes, materials = host.camera._meshes(None)
    native = raycast(meshes, view.camera, unit=False)
    (wire_mesh,) = materials
    on_wire = native.pixels[native.mesh == wire_mesh]
    seen = np.isin(view.geoms, engine.ids.wire_geoms)
    assert len(on_wire) > 1000
    assert seen[on_wire].mean() > 0.97 and seen.sum() == pytest.approx(len(on_wire), rel=0.03)
    depth = view.depth.ravel()[on_wire] - native.t[native.mesh == wire_mesh]
    assert np.median(np.abs(depth)) < 3e-4
    rollers = range(wire_mesh - 3, wire_mesh)  # roller_meshes: the centre roller, the die, the bending roller
    for name, mesh in zip(("centre_roller", "die", "bending_roller"), rollers, strict=True):
        mine, theirs = view.geoms == engine.geom(name), native.pixels[native.mesh == mesh]
        assert len(theirs) > 300 and mine[theirs].mean() > 0.95 and mine.sum() == pytest.approx(len(theirs), rel=0.05)


def test_the_fingers_stop_on_the_wire_and_carry_it_with_the_hand(lockstep):
    """The wire across the open fingers: closing, the gripper replies it holds the wire at its
    diameter; MuJoCo's pads stop on its segments (2.9 mm apart), the true
    world holds it, and it moves with the hand; opening lets it go where the hand left it."""
    host, engine, world, client = lockstep.host, lockstep.host.engine, lockstep.host.world, lockstep.client
    tcp = host.arm.robot.fk(host.arm.configuration())
    across = pin.SE3(pin.utils.rotate("z", np.pi / 2), np.zeros(3))  # the wire along the tcp's x, across the fingers
    world.place("wire", tcp * across * pin.SE3(np.eye(3), np.array([0.0, -0.1, 0.0])))  # 100 mm along it between them
    reply = client.request("gripper", "close")
    assert reply["holding"] == "wire" and reply["width"] == pytest.approx(0.0029)
    assert lockstep.wait_until(lambda: client.state("gripper").message["width"] == reply["width"], simulated_s=1.0)
    with engine.lock:
        assert engine.held() == "wire" and engine.finger_width() == pytest.approx(0.0029, abs=3e-4)
    assert world.held == "wire" and client.state("gripper").message["holding"] == "wire"
    q = np.array(client.state("arm").message["q"])
    client.request("arm", "move", {"times": [0.0, 1.0], "positions": [q.tolist(), (q + 0.1).tolist()]})
    lockstep.advance(1.5)
    moved = host.arm.robot.fk(host.arm.configuration())
    assert np.linalg.norm(moved.translation - tcp.translation) > 0.03
    with engine.lock:
        assert engine.held() == "wire"
        segments = engine.data.geom_xpos[engine.ids.wire_geoms].copy()
    assert np.linalg.norm(segments - moved.translation, axis=1).min() < 0.002  # still between the fingers
    in_hand = world.in_hand
    client.request("gripper", "open")
    lockstep.advance(0.5)
    assert world.held is None and engine.held() is None
    assert np.allclose(world.poses["wire"].translation, (moved * in_hand).translation, atol=1e-4)


@pytest.fixture(scope="module")
def pentagon(tmp_path_factory):
    return bend(tmp_path_factory.mktemp("pentagon"))


def test_the_pentagon_is_bent_on_mujoco_within_the_rmse_goal(pentagon):
    """As natively (tests/workflows/test_bend.py): every bend taken by the true wire within 1.5°
    of its goal (72-73.4°: the first and last turn further, towards the corner the wire leaves
    open), the springback seen by MuJoCo's camera at each bend, the final shape within
    1.5 mm RMSE of the goal as seen and as it truly is."""
    result, events, wire = pentagon
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    assert found["rmse_mm"] < RMSE_GOAL_MM and found["rmse_mm_true_sim"] < RMSE_GOAL_MM
    assert found["goal_seen"] > 0.95
    assert len(wire.bends) == len(found["bends_made"]) == 4
    for row in found["bends_made"]:
        assert abs(row["true_angle_deg"] - row["goal_deg"]) < 1.5, row
    assert not recoveries(events, "springback_update_skipped")
    # natively within 0.5°; MuJoCo's capsules, rendered, within three of the model's measurement
    # σ (0.5°): measured 0.18-0.84° off with the pentagon's four 72° bends, 0.7-1.19° with its fit
    # whose first and last bends turn 73.4°
    for row in found["bends_made"][1:]:
        assert row["springback_deg"] == pytest.approx(row["true_springback_deg"], abs=3 * MEASUREMENT_NOISE_DEG)


def test_a_bend_that_stalls_twice_stops_the_run_safely_on_mujoco(tmp_path):
    """The bender's faults act on its drive, whatever the engine: the second bend stalling at its
    press and its retry ends the run as a fault naming it, one bend made, the drive reset twice."""
    faults = (
        "  - {driver: bender, kind: stall, when: {count: 5}, duration_s: 0.5}\n"
        "  - {driver: bender, kind: stall, when: {count: 6}, duration_s: 0.5}\n"
    )
    result, events, wire = bend(tmp_path, faults)
    assert result.status == "FAULT" and result.exit_code == 3
    assert "failed twice" in result.message and "EMCY 8611h" in result.message
    (state,) = [e for e in events if e["event"] == "wire_state"]
    assert len(state["bends_made"]) == 1 and len(wire.bends) == 1
    assert len(recoveries(events, "bender_reset")) == 2


def test_a_wire_beside_pens_is_refused_on_mujoco_naming_it():
    bend_cell, pens = load_scene("bend", None, None), load_scene("cylinder", None, None).pens
    with pytest.raises(LoadError, match="a cell with a wire has no pens nor workpiece"):
        check_engine(replace(bend_cell, pens=pens), "mujoco", None)
    assert check_engine(bend_cell, "mujoco", None) == "mujoco"
