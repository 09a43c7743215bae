"""The simulated drivers on MuJoCo (``--engine mujoco``): the same bus contract as the native
cell's, the arm where its servos have it, the gripper holding what its pads really squeeze, the
wrist reading MuJoCo's sensor; the draw tree runs on it unchanged. Simulated time only."""

import io
import json
import math

import numpy as np
import pinocchio as pin
import pytest
from support import Lockstep

from shokunin.bus import BusError
from shokunin.cell import Cell
from shokunin.cli import main
from shokunin.engines.mujoco.mjcf import PEN_MASS
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import collision_world
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.kinematics import solve_ik
from shokunin.skills.motion.timing import Limits, time_parameterize

HOME = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]


@pytest.fixture()
def lockstep():
    cell = Lockstep(scene="cylinder", engine="mujoco")
    yield cell
    cell.close()


def move(lockstep, goal, duration_s=None):
    """Send a move to ``goal`` (time-parameterised from where the arm is); its reply."""
    client, robot = lockstep.client, lockstep.host.arm.robot
    start = np.array(client.state("arm").message["q"])
    limits = Limits(robot.velocity_limit, np.full(robot.nq, 3.0), np.full(robot.nq, 30.0))
    trajectory = time_parameterize(np.array([start, goal]), limits, dt=0.008)
    message = {"times": trajectory.times.tolist(), "positions": trajectory.positions.tolist()}
    return client.request("arm", "move", message), trajectory.times[-1]


def arrive(lockstep, goal):
    client = lockstep.client
    reply, duration = move(lockstep, goal)
    assert lockstep.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], duration + 0.6)


def test_a_move_arrives_its_state_lagging_the_plan_then_converging(lockstep):
    client = lockstep.client
    goal = np.array(HOME) + [0.2, 0.1, 0.0, 0.0, 0.0, 0.0]
    reply, duration = move(lockstep, goal)
    lockstep.advance(duration / 2)
    halfway = np.array(client.state("arm").message["q"])
    assert 0.01 < halfway[0] < 0.19 and client.state("arm").message["moving"]
    assert lockstep.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], duration + 0.6)
    assert np.abs(np.array(client.state("arm").message["q"]) - goal).max() < 5e-4  # measured, not told


def test_a_stop_holds_the_arm_where_it_is(lockstep):
    client = lockstep.client
    reply, duration = move(lockstep, np.array(HOME) + [0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    lockstep.advance(duration / 3)
    stopped = np.array(client.request("arm", "stop")["q"])
    lockstep.advance(0.5)
    state = client.state("arm").message
    assert not state["moving"] and abs(state["q"][0] - stopped[0]) < 0.02 and state["q"][0] < 0.25


def test_a_nan_move_moves_nothing(lockstep):
    client = lockstep.client
    before = client.state("arm").message["q"]
    positions = [HOME, [math.nan] + HOME[1:]]
    payload = json.dumps({"times": [0.0, 1.0], "positions": positions})  # NaN: not JSON, refused as such
    with pytest.raises(BusError):
        client.request("arm", "move", json.loads(payload))
    lockstep.advance(0.2)
    assert np.abs(np.array(client.state("arm").message["q"]) - before).max() < 1e-6


def test_the_gripper_closes_on_a_pen_holds_it_up_and_the_wrist_reads_its_weight(lockstep):
    host, client = lockstep.host, lockstep.client
    robot, pen = host.arm.robot, host.scene.pen("black")
    grasp = pen_grasps(pen.length, 2 * pen.radius, offsets=(0.0,), angles_deg=(0,), flips=False)[0]
    world = collision_world(host.scene)
    for other in host.scene.pens:
        world.remove(other.name)
    target = pen.pose * grasp.object_T_tcp * pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.006]))
    above = solve_ik(robot, pin.SE3(target.rotation, target.translation + [0, 0, 0.05]), seed=robot.home, world=world)
    at = solve_ik(robot, target, seed=above.q)
    assert above.success and at.success
    arrive(lockstep, above.q)
    arrive(lockstep, at.q)
    reply = client.request("gripper", "close")
    assert reply == {"ok": True, "holding": "black", "width": pytest.approx(2 * pen.radius)}
    shows = {"holding": "black", "width": reply["width"]}
    assert lockstep.wait_until(lambda: client.state("gripper").message.items() >= shows.items(), simulated_s=0.5)
    arrive(lockstep, above.q)
    lockstep.advance(0.2)
    state = client.state("gripper").message
    assert state["holding"] == "black"
    in_hand = host.engine.in_hand("black")
    assert np.allclose(state["true_in_hand"]["xyz"], in_hand.translation, atol=1e-3)
    assert host.engine.body_pose("black").translation[2] > pen.pose.translation[2] + 0.04  # carried up
    flange = robot.fk(np.array(client.state("arm").message["q"]), "flange")
    samples = []
    for _ in range(100):  # 0.35 N of noise on each: the mean of 100 is within 0.04 N
        lockstep.advance(0.006)
        samples.append(flange.rotation @ np.array(client.state("ft").message["force"]))  # world
    assert np.mean(samples, axis=0) == pytest.approx([0.0, 0.0, -PEN_MASS * 9.81], abs=0.12)  # the pen's weight


def test_in_hand_slip_is_refused_on_load_naming_it(tmp_path, capsys):
    faults = tmp_path / "faults.yaml"
    faults.write_text(
        "faults:\n  - {driver: ft, kind: in_hand_slip, when: {stroke: 0, point: 4}, angle_deg: 6, duration_s: 0.2}\n"
    )
    assert main(["run", "draw", "--engine", "mujoco", "--faults", str(faults)]) == 2
    error = capsys.readouterr().err
    assert "in_hand_slip" in error and "slip is physical" in error


@pytest.fixture(scope="module")
def mujoco_draw(tmp_path_factory):
    """``shokunin run draw --engine mujoco`` (lockstep): its result and journal (the same seed's
    journal twice, quiet and loaded: tests/workflows/test_determinism.py)."""
    tree = load_tree("draw", {})
    cell = Cell.for_tree(tree, rate=None, engine="mujoco")
    log = tmp_path_factory.mktemp("draw") / "journal.jsonl"
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240, seed=0)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


@pytest.mark.slow
def test_the_draw_tree_draws_the_circle_on_the_cylinder_on_mujoco(mujoco_draw):
    result, events = mujoco_draw
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage"] >= 0.95 and figures["trace_rmse_mm"] < 1.0, figures


@pytest.mark.slow
def test_the_force_mode_holds_the_commanded_force_on_mujoco(mujoco_draw):
    _, events = mujoco_draw
    (drawn,) = [event for event in events if event.get("event") == "stroke_force"]
    along = np.array(drawn["along_n"])
    pressed = along[np.argmax(along > 0.8 * drawn["commanded_n"]) :]  # from the touch on
    assert np.median(pressed) == pytest.approx(drawn["commanded_n"], rel=0.1)
    assert np.percentile(pressed, 95) < 1.5 * drawn["commanded_n"]  # held, not chattering on and off
    assert np.median(drawn["across_n"]) < 0.45 * drawn["commanded_n"]  # the tip's friction, 0.3


@pytest.mark.slow
def test_the_default_grip_holds_the_pen_at_the_default_force_on_mujoco(mujoco_draw):
    _, events = mujoco_draw  # 60 N grip, 3 N along the pen: no slippage (a weak grip's: test_mujoco_slip.py)
    assert not [e for e in events if e.get("event") == "recovery"]
    assert all(e.get("slip") is None for e in events if e.get("event") == "stroke_force")


def test_a_cell_gone_unstable_in_mujoco_is_lost_whole_not_reset(lockstep):
    """MuJoCo resets a cell whose state is not finite to its model's start; no driver may go on
    from that: the physics' step fails, every driver leaves the bus, the run names MuJoCo."""
    engine = lockstep.host.engine
    with engine.lock:
        engine.data.qvel[engine.ids.arm_dofs[0]] = math.nan
    lockstep.advance(0.1)
    (device, error), *_ = lockstep.host.failures
    assert device == "mujoco" and "unstable" in error and "not finite at DOF 0" in error, error
    assert lockstep.cell.lost(wait_s=5.0) == ["mujoco"]  # the drivers it took along are not named
    devices = [driver.endpoint.device for driver in lockstep.host.drivers]
    assert lockstep.wait_until(lambda: not any(lockstep.client.alive(d) for d in devices), simulated_s=1.0)
