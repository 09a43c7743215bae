"""Wire grasps, their force rating (eq. 5.5) and the bending cell's task and motion planning."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.bend import goals as bend_goals
from shokunin.skills.bend import parameters as bend_parameters
from shokunin.skills.bend.bender import WIRE_HEIGHT, Bender
from shokunin.skills.bend.grasps import bearable_force, wire_grasps
from shokunin.skills.bend.motion import HELD_WIRE, HOLD, LIFT, BendingCell, plan_bending, with_handle
from shokunin.skills.motion.planning import densify
from shokunin.skills.motion.robot import Robot

BENDER = Bender()


def two_link_jacobian(l1: float, l2: float, q1: float, q2: float) -> np.ndarray:
    """The planar arm's tip Jacobian (x, y rows; z row zero), by hand."""
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12], [0.0, 0.0]])


def test_the_force_lp_matches_the_hand_computed_planar_two_link_arm():
    # Elbow at 90°, links 0.5 m: J = [[-0.5, -0.5], [0.5, 0]]. A load f along +x needs
    # τ = -Jᵀ f = (0.5 f, 0.5 f); along +y, τ = (-0.5 f, 0): only the shoulder feels it.
    jacobian = two_link_jacobian(0.5, 0.5, 0.0, np.pi / 2)
    limits = np.array([10.0, 4.0])
    x, y, z = np.eye(3)
    assert bearable_force([jacobian], [x], -limits, limits) == pytest.approx(8.0)  # the elbow's 4 N·m / 0.5 m
    assert bearable_force([jacobian], [y], -limits, limits) == pytest.approx(20.0)  # the shoulder's 10 N·m / 0.5 m
    assert bearable_force([jacobian], [z], -limits, limits) == np.inf  # out of the arm's plane: no joint feels it
    # The sign matters when the limits are not symmetric: +x loads the elbow positively.
    assert bearable_force([jacobian], [x], -limits, np.array([10.0, 1.0])) == pytest.approx(2.0)
    assert bearable_force([jacobian], [-x], -limits, np.array([10.0, 1.0])) == pytest.approx(8.0)
    # Over several configurations the grasp bears the least of them.
    stretched = two_link_jacobian(0.5, 0.5, 0.0, 0.0)  # J = [[0, 0], [1, 0.5]]: +y loads both joints
    assert bearable_force([stretched], [y], -limits, limits) == pytest.approx(8.0)  # min(10 / 1, 4 / 0.5)
    assert bearable_force([jacobian, stretched], [x, y], -limits, limits) == pytest.approx(8.0)
    assert bearable_force([jacobian, stretched], [y, y], -limits, limits) == pytest.approx(8.0)


def test_the_wire_grasp_set_is_the_thesis_624_each_closing_across_the_wire():
    grasps = wire_grasps(0.0029)
    assert len(grasps) == 13 * 24 * 2 and len({g.name for g in grasps}) == len(grasps)
    along = np.array([0.0, 1.0, 0.0])
    approaches = set()
    for grasp in grasps:
        rotation = grasp.object_T_tcp.rotation
        assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.linalg.det(rotation) == pytest.approx(1.0)
        assert rotation[:, 1] @ along == pytest.approx(0.0, abs=1e-12)  # the fingers close across the wire
        approaches.add(round(np.degrees(np.arccos(np.clip(rotation[:, 2] @ along, -1, 1)))))
        assert np.allclose(grasp.object_T_tcp.translation, 0.0) and grasp.opening == 0.0029
    assert approaches == set(range(0, 181, 15))


@pytest.fixture(scope="module")
def pentagon_plan():
    _, fine = bend_parameters.parameterize(bend_goals.pentagon(), BENDER.radius, tolerance=2e-3)
    bending = with_handle(fine.bending)
    cell = BendingCell(Robot("xarm7"), BENDER)
    return cell, bending, plan_bending(cell, bending, timeout=60.0)


def test_a_pentagon_is_planned_far_bend_first_feeding_the_wire_on_between_bends(pentagon_plan):
    cell, bending, plan = pentagon_plan
    assert plan.success, plan.reason
    assert plan.order == (3, 2, 1, 0)  # no pick-and-place, no unstable bend
    assert [motion.kind for motion in plan.motions] == ["pulling"] * 3
    assert 0 < plan.grasps_common <= plan.grasps_total == 624
    poses = cell.poses(bending, plan.order)
    tcp_in_hold = plan.grasp.plan.grasp.object_T_tcp
    for q, pose, bend in zip(plan.configurations, poses, plan.order):
        reached = cell.robot.fk(q)
        target = pose.hold * tcp_in_hold
        assert np.linalg.norm(reached.translation - target.translation) < 1e-3
        assert np.linalg.norm(pin.log3(reached.rotation.T @ target.rotation)) < 1e-2
        # The wire straight from the hand to the rollers: the holding point on the machine's feed
        # line, as far before the die as the bend lies from it.
        in_machine = cell.machine.actInv(pose.hold).translation
        expected = [BENDER.radius, -(bending.bends[bend].position - HOLD), WIRE_HEIGHT]
        assert np.allclose(in_machine, expected, atol=2e-3)


def test_the_pulling_motion_is_a_straight_tool_path_along_the_feed_line_and_collision_free(pentagon_plan):
    cell, _, plan = pentagon_plan
    feed = cell.pull_direction
    cell.world.regrasp(HELD_WIRE, plan.grasp.plan.grasp.object_T_tcp.inverse())
    for motion in plan.motions:
        points = np.array([cell.robot.fk(q).translation for q in motion.path])
        offsets = points - points[0]
        across = offsets - np.outer(offsets @ feed, feed)
        assert np.abs(across).max() < 1e-3  # the hand stays on the line through the rollers
        assert np.all(np.diff(offsets @ feed) >= -1e-6)  # feeding the wire on into the machine, never back
        assert not any(cell.world.in_collision(q) for q in motion.path)


def test_the_best_rated_grasp_is_the_one_planned_and_bears_more_than_the_arms_payload(pentagon_plan):
    _, _, plan = pentagon_plan
    assert plan.grasp.force == pytest.approx(plan.max_force)
    assert plan.max_force > 3.5 * 9.81  # well over the xArm7's 3.5 kg payload, as the thesis found for YuMi


def test_a_machine_out_of_reach_prunes_orders_for_want_of_a_common_grasp_and_fails_with_the_reason():
    _, fine = bend_parameters.parameterize(bend_goals.pentagon(), BENDER.radius, tolerance=2e-3)
    far = pin.SE3(np.eye(3), np.array([1.5, 0.0, 0.1]))
    cell = BendingCell(Robot("xarm7"), BENDER, far)
    grasps = wire_grasps(2 * BENDER.wire_radius, approach_step=np.radians(45), rotation_step=np.radians(90))
    plan = plan_bending(cell, with_handle(fine.bending), grasps, timeout=20.0)
    assert not plan.success and plan.reason.startswith("no feasible bending order left: bend ")
    motion_pruned = [reason for reason in plan.pruned.values() if reason.startswith("no common grasp")]
    assert motion_pruned and plan.sequence_attempts == len(motion_pruned)
    assert "no common grasp reaches bend" in plan.reason  # the bends blamed, with why


def test_a_3d_polygon_needs_pick_and_place_which_lifts_the_wire_over_the_rollers_without_collision():
    _, fine = bend_parameters.parameterize(bend_goals.polygon_3d(), BENDER.radius, tolerance=2e-3)
    bending = with_handle(fine.bending)
    cell = BendingCell(Robot("xarm7"), BENDER)
    plan = plan_bending(cell, bending, timeout=60.0)
    assert plan.success, plan.reason
    lifts = [motion for motion in plan.motions if motion.kind == "pick_and_place"]
    assert lifts
    cell.world.regrasp(HELD_WIRE, plan.grasp.plan.grasp.object_T_tcp.inverse())
    up = cell.machine.rotation[:, 2]
    for motion in lifts:
        heights = np.array([cell.robot.fk(q).translation @ up for q in motion.path])
        assert heights.max() - heights[0] >= LIFT - 1e-4 and heights.max() - heights[-1] >= LIFT - 1e-4
        assert not any(cell.world.in_collision(q) for q in densify(motion.path, 0.01))
    for q, motion in zip(plan.configurations[1:], plan.motions):
        assert np.allclose(motion.path[-1], q)


def test_a_bending_set_without_room_for_the_hand_is_refused_with_the_reason():
    _, fine = bend_parameters.parameterize(bend_goals.polygon_3d(), BENDER.radius, tolerance=2e-3)
    cell = BendingCell(Robot("xarm7"), BENDER)
    with pytest.raises(ValueError, match="lies 30.8 mm along the wire: the hand needs 40 mm of straight before it"):
        plan_bending(cell, fine.bending)  # the 40 mm edge's arc starts 9.2 mm before its corner; no handle
