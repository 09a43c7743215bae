"""Robot models, forward kinematics against the UR3's published DH parameters, Jacobians and IK."""

import sys
import threading

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot

UR3_DH = [  # (d, a, alpha), Universal Robots' published UR3 parameters, m / rad
    (0.1519, 0.0, np.pi / 2),
    (0.0, -0.24365, 0.0),
    (0.0, -0.21325, 0.0),
    (0.11235, 0.0, np.pi / 2),
    (0.08535, 0.0, -np.pi / 2),
    (0.0819, 0.0, 0.0),
]


def dh_flange(q):
    pose = np.eye(4)
    for theta, (d, a, alpha) in zip(q, UR3_DH):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        pose = pose @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return pose


@pytest.fixture(scope="module")
def ur3():
    return Robot("ur3")


def test_ur3_flange_matches_the_dh_model(ur3):
    base_link_to_dh_base = pin.SE3(pin.utils.rotate("z", np.pi), np.zeros(3))  # ROS-I base_link faces -x
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        ours = base_link_to_dh_base * ur3.fk(q, "flange")
        assert np.allclose(ours.translation, dh_flange(q)[:3, 3], atol=1e-4)
        assert np.allclose(ours.rotation[:, 2], dh_flange(q)[:3, 2], atol=1e-4)  # the tool axis


def test_tcp_sits_between_the_fingertips_on_the_tool_axis(ur3):
    q = np.array([0.3, -1.2, 1.0, -0.5, 1.2, 0.4])
    flange, tcp = ur3.fk(q, "flange"), ur3.fk(q, "tcp")
    assert np.allclose(tcp.translation, flange.translation + flange.rotation[:, 2] * ur3.gripper.tcp_offset)


def test_jacobian_matches_finite_differences(ur3):
    q = np.array([0.2, -0.9, 1.1, -0.4, 0.8, 0.1])
    jacobian = ur3.jacobian(q)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        moved = (ur3.fk(q + dq).translation - ur3.fk(q - dq).translation) / (2 * h)
        assert np.allclose(jacobian[:3, j], moved, atol=1e-5)


@pytest.mark.parametrize("arm,dof", [("ur3", 6), ("xarm7", 7), ("panda", 7)])
def test_ik_round_trips_over_random_reachable_poses(arm, dof):
    robot = Robot(arm)
    assert robot.nq == dof
    rng = np.random.default_rng(1)
    results = []
    for _ in range(40):
        target = robot.fk(robot.random_configuration(rng))
        results.append(solve_ik(robot, target, rng=rng))
    solved = [r for r in results if r.success]
    assert len(solved) / len(results) >= 0.9, [r.reason for r in results if not r.success]
    for result in solved:
        assert result.position_error < 1e-4 and result.rotation_error < 1e-3
        assert robot.within_limits(result.q)


def test_free_tool_axis_aligns_the_axis_and_leaves_the_spin(ur3):
    q = np.array([0.1, -1.0, 1.2, -1.7, -1.5, 0.0])
    target = ur3.fk(q) * pin.SE3(pin.utils.rotate("z", 2.0), np.zeros(3))
    result = solve_ik(ur3, target, seed=q, options=IKOptions(free_axis=True, restarts=0))
    assert result.success
    reached = ur3.fk(result.q)
    assert np.allclose(reached.translation, target.translation, atol=1e-4)
    assert reached.rotation[:, 2] @ target.rotation[:, 2] > np.cos(1e-3)
    assert np.max(np.abs(result.q - q)) < 1e-3  # nothing had to move: the spin is free


def test_ik_failures_say_why():
    robot = Robot("ur3")
    far = pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.3]))
    assert solve_ik(robot, far, options=IKOptions(restarts=2)).reason == "unreachable"
    q = np.array([1.0, -1.0, 1.0, -1.0, 1.0, 0.5])
    target = robot.fk(q)
    robot.lower[0], robot.upper[0] = -0.2, 0.2  # the base may no longer turn to 1.0 rad
    assert solve_ik(robot, target, seed=q, options=IKOptions(restarts=3)).reason == "joint_limits"


def test_whole_turns_bring_a_configuration_nearest_another_without_leaving_the_limits(ur3):
    q = np.array([4.07, 3.94, -1.27, 3.53, 0.67, -4.43])  # an IK branch a whole turn away on four joints
    reference = np.array([-0.63, -0.81, 2.27, -2.87, 1.78, -0.93])
    turned = ur3.nearest_turns(q, reference)[0]
    assert np.allclose(turned, [4.07 - 2 * np.pi, 3.94 - 2 * np.pi, -1.27, 3.53 - 2 * np.pi, 0.67, -4.43 + 2 * np.pi])
    assert ur3.fk(turned).isApprox(ur3.fk(q), 1e-9)  # the same pose
    path = np.array(
        [q, q + [0.0, 0.0, 0.0, 0.0, 0.0, 4.5]]
    )  # its last joint then runs to 0.07: 6.35, past 2π, once turned...
    assert ur3.nearest_turns(path, reference)[:, 5] == pytest.approx(path[:, 5])  # ... so that joint is left as it was


def test_threads_computing_kinematics_on_one_robot_share_no_buffers():
    """Pinocchio computes in a data object; each thread has its own, so a driver's thread and a
    planner's worker never read each other's half-done forward kinematics."""
    robot = Robot("ur3")
    configurations = [robot.home, robot.home + 0.4]
    expected = [robot.fk(q).homogeneous for q in configurations]
    wrong = []

    def compute(k: int) -> None:
        for _ in range(3000):
            if not np.allclose(robot.fk(configurations[k]).homogeneous, expected[k]):
                wrong.append(k)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads switch between any two Pinocchio calls
    try:
        threads = [threading.Thread(target=compute, args=(k,)) for k in (0, 1)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert wrong == []
