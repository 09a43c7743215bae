"""The simulated gripper closes on the pen that is really between its fingers, and carries it."""

import numpy as np
import pinocchio as pin
import pytest
from support import Lockstep

from shokunin.scene import collision_world
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.kinematics import solve_ik
from shokunin.skills.motion.timing import Limits, time_parameterize


@pytest.fixture()
def lockstep():
    cell = Lockstep(scene="cylinder")  # in lockstep: the test waits on simulated time
    yield cell
    cell.close()


@pytest.fixture()
def cell(lockstep):
    return lockstep.host, lockstep.client


def move_to(lockstep, robot, goal):
    client = lockstep.client
    start = np.array(client.state("arm").message["q"])
    limits = Limits(robot.velocity_limit, np.full(robot.nq, 3.0), np.full(robot.nq, 30.0))
    trajectory = time_parameterize(np.array([start, goal]), limits, dt=0.008)
    reply = client.request(
        "arm", "move", {"times": trajectory.times.tolist(), "positions": trajectory.positions.tolist()}
    )
    duration = trajectory.times[-1]
    assert lockstep.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], duration + 0.5)


def test_closing_on_a_pen_holds_it_at_its_true_in_hand_pose_and_carries_it(lockstep):
    host, client = lockstep.host, lockstep.client
    robot = host.arm.robot
    pen = host.scene.pen("black")
    grasp = pen_grasps(pen.length, 2 * pen.radius, offsets=(0.0,), angles_deg=(0,), flips=False)[0]
    world = collision_world(host.scene)
    world.allow("black", "hande_finger_left")
    world.allow("black", "hande_finger_right")
    for other in host.scene.pens:  # its neighbours in the tray are the grasp reasoning's concern, not the gripper's
        if other.name != "black":
            world.remove(other.name)
    # The fingertips reach 10 mm past the tcp: grasp 6 mm above the pen's axis to clear the tray floor.
    target = pen.pose * grasp.object_T_tcp * pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.006]))
    ik = solve_ik(robot, target, seed=robot.home, world=world)
    assert ik.success, ik.reason
    move_to(lockstep, robot, ik.q)
    reply = client.request("gripper", "close")
    assert reply["holding"] == "black" and reply["width"] == pytest.approx(0.01)
    assert lockstep.wait_until(lambda: client.state("gripper").message["holding"] == "black", simulated_s=0.1)
    in_hand = client.state("gripper").message["true_in_hand"]
    assert np.allclose(in_hand["xyz"], target.actInv(pen.pose).translation, atol=1e-3)  # where it really was
    lifted = solve_ik(robot, pin.SE3(target.rotation, target.translation + [0, 0, 0.05]), seed=ik.q)
    move_to(lockstep, robot, lifted.q)
    tcp = robot.fk(np.array(client.state("arm").message["q"]))
    assert host.world.pose("black", tcp).translation[2] == pytest.approx(pen.pose.translation[2] + 0.05, abs=1e-3)
    client.request("gripper", "open")
    assert host.world.held is None
    assert host.world.pose("black", robot.fk(robot.home)).translation[2] == pytest.approx(
        pen.pose.translation[2] + 0.05, abs=1e-3
    )


def test_closing_on_nothing_shuts_the_jaw(cell):
    _, client = cell
    assert client.request("gripper", "close") == {"ok": True, "width": 0.0, "holding": None}
    assert client.request("gripper", "open")["width"] == pytest.approx(0.05)


def test_closing_again_on_a_held_pen_keeps_holding_it(cell):
    host, client = cell
    host.world.held, host.world.in_hand = "black", pin.SE3.Identity()
    reply = client.request("gripper", "close")
    assert reply["holding"] == "black" and host.world.held == "black"
