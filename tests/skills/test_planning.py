"""Joint-space planning, tool paths, time parameterisation and the FK-based optimisation planner."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.motion.collision import CollisionWorld, box
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.optimize import DrawingTolerances, optimize_drawing_path
from shokunin.skills.motion.planning import (
    EdgeValidator,
    bisection_order,
    cartesian_path,
    densify,
    ik_sequence,
    interpolate_pose,
    plan_motion,
)
from shokunin.skills.motion.robot import Robot
from shokunin.skills.motion.timing import Limits, time_parameterize

HOME = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def cell():
    robot = Robot("ur3")
    world = CollisionWorld(robot)
    world.add("table", box([1.5, 1.5, 0.02]), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.0101])))
    world.add("pillar", box([0.06, 0.06, 0.6]), pin.SE3(np.eye(3), np.array([0.25, 0.25, 0.3])))
    return robot, world


def hand_at(robot, world, xyz):
    result = solve_ik(robot, pin.SE3(DOWN, np.array(xyz)), seed=HOME, world=world)
    assert result.success
    return result.q


def test_planned_paths_are_collision_free_when_rechecked_densely(cell):
    robot, world = cell
    start, goal = hand_at(robot, world, [0.35, 0.05, 0.15]), hand_at(robot, world, [0.05, 0.35, 0.15])
    straight = densify(np.array([start, goal]), 0.005)
    assert any(world.in_collision(q) for q in straight)  # the pillar is in the way
    plan = plan_motion(world, start, goal, time_limit_s=10.0)
    assert plan.success, plan.detail
    assert np.allclose(plan.path[0], start) and np.allclose(plan.path[-1], goal)
    assert not any(world.in_collision(q) for q in densify(plan.path, 0.002))


def test_an_edge_is_refused_when_a_state_between_its_free_ends_collides(cell):
    """The planner's edge check looks between the ends, at the resolution asked for, and passes
    an edge whose every state no joint moves more than that between is free."""
    from ompl import base as ob

    robot, world = cell
    start, goal = hand_at(robot, world, [0.35, 0.05, 0.15]), hand_at(robot, world, [0.05, 0.35, 0.15])
    space = ob.RealVectorStateSpace(robot.nq)
    bounds = ob.RealVectorBounds(robot.nq)
    bounds.setLow(-7.0)
    bounds.setHigh(7.0)
    space.setBounds(bounds)
    info = ob.SpaceInformation(space)
    check = EdgeValidator(info, world, 0.02)
    a, b = space.allocState(), space.allocState()

    def edge(p, q) -> bool:
        for i in range(robot.nq):
            a[i], b[i] = float(p[i]), float(q[i])
        return check.checkMotion(a, b)

    assert not world.in_collision(start) and not world.in_collision(goal)
    assert not edge(start, goal)  # the pillar stands between
    plan = plan_motion(world, start, goal, time_limit_s=10.0)
    assert all(edge(p, q) for p, q in zip(plan.path[:-1], plan.path[1:]))


def test_bisection_order_checks_every_state_once_far_end_first():
    for count in (1, 2, 7, 16, 50):
        order = bisection_order(count)
        assert order[0] == count and sorted(order) == list(range(1, count + 1))
    assert list(bisection_order(8)[:3]) == [8, 4, 2]


def test_paths_planned_without_a_finer_recheck_are_free_at_the_edge_resolution(cell):
    """With ``verify_resolution`` no finer than ``resolution`` there is no second check: the
    edges the planner checked are the path's, at that resolution."""
    robot, world = cell
    start, goal = hand_at(robot, world, [0.35, 0.05, 0.15]), hand_at(robot, world, [0.05, 0.35, 0.15])
    plan = plan_motion(world, start, goal, time_limit_s=10.0, simplify=False, verify_resolution=0.02)
    assert plan.success, plan.detail
    assert not world.in_collision_batch(densify(plan.path, 0.02)).any()


def test_rrt_star_is_selectable_and_uses_its_time_to_improve_the_path(cell):
    robot, _ = cell
    open_world = CollisionWorld(robot)
    start, goal = hand_at(robot, open_world, [0.35, 0.05, 0.15]), hand_at(robot, open_world, [0.05, 0.35, 0.15])
    plan = plan_motion(open_world, start, goal, planner="rrtstar", time_limit_s=1.0, try_direct=False)
    assert plan.success, plan.detail
    assert plan.planning_s >= 1.0  # an optimising planner runs to its time limit
    assert not any(open_world.in_collision(q) for q in densify(plan.path, 0.002))


def test_planning_from_a_colliding_start_says_so(cell):
    robot, world = cell
    folded = np.array([0.0, -1.57, 3.1, 0.0, 0.0, 0.0])
    plan = plan_motion(world, folded, HOME)
    assert not plan.success and plan.reason == "invalid_start" and "touches" in plan.detail


def test_interpolate_pose_is_a_straight_line_with_slerp():
    turn = pin.utils.rotate("x", 0.7)
    a = pin.SE3(turn, np.array([0.0, 0.0, 0.0]))
    b = pin.SE3(turn @ pin.utils.rotate("z", np.pi / 2), np.array([0.2, 0.0, 0.0]))
    middle = interpolate_pose(a, b, 0.5)
    assert np.allclose(middle.translation, [0.1, 0.0, 0.0])  # not the screw motion's arc
    assert np.allclose(middle.rotation, turn @ pin.utils.rotate("z", np.pi / 4))  # about a's own z


def test_cartesian_pull_follows_a_straight_line_continuously(cell):
    robot, world = cell
    start = pin.SE3(DOWN, np.array([0.30, -0.10, 0.15]))
    end = pin.SE3(DOWN, np.array([0.30, 0.05, 0.15]))
    seed = solve_ik(robot, start, seed=HOME).q
    path = cartesian_path(robot, start, end, seed, step=0.002, world=world)
    assert path.success
    assert len(path.configurations) == 76
    for q in path.configurations:
        p = robot.fk(q).translation
        assert abs(p[0] - 0.30) < 1e-4 and abs(p[2] - 0.15) < 1e-4
    assert np.max(np.abs(np.diff(path.configurations, axis=0))) < 0.1


def test_ik_sequence_detects_a_discontinuity(cell):
    robot, _ = cell
    q = np.array([0.2, -1.3, 1.5, -1.8, -1.57, 0.0])
    pose = robot.fk(q)
    flipped = pose * pin.SE3(pin.utils.rotate("z", np.pi), np.zeros(3))  # the wrist must turn half round
    result = ik_sequence(robot, [pose, flipped], q)
    assert not result.success and result.failed_index == 1 and result.reason == "discontinuity"
    free = ik_sequence(robot, [pose, flipped], q, options=IKOptions(restarts=0, free_axis=True))
    assert free.success  # with the spin free there is nothing to turn


def check_limits(trajectory, limits):
    dt = np.diff(trajectory.times)
    assert np.all(np.abs(trajectory.velocities) <= limits.velocity + 1e-9)
    assert np.all(np.abs(trajectory.accelerations) <= limits.acceleration + 1e-9)
    jerk = np.diff(trajectory.accelerations, axis=0) / dt[:, None]
    assert np.all(np.abs(jerk[dt > 1e-4]) <= limits.jerk * 1.001)


def test_ruckig_trajectories_respect_every_limit_and_stay_on_the_checked_segments():
    limits = Limits(np.array([1.0, 0.8, 1.2]), np.array([2.0, 1.5, 3.0]), np.array([10.0, 8.0, 20.0]))
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, -0.3], [1.4, 0.2, 0.4], [2.0, 1.0, 0.4]])
    trajectory = time_parameterize(path, limits, dt=0.002)
    check_limits(trajectory, limits)
    assert np.allclose(np.diff(trajectory.times)[:-1], 0.002)  # every dt, whatever the segments
    for waypoint in path:  # it stops there (at rest, so the nearest dt sample is within 1e-6)
        assert np.min(np.linalg.norm(trajectory.positions - waypoint, axis=1)) < 1e-6
    assert np.allclose(trajectory.positions[-1], path[-1]) and np.allclose(trajectory.velocities[-1], 0.0)
    for p in trajectory.positions:  # every sample lies on one of the straight segments
        distances = []
        for a, b in zip(path[:-1], path[1:]):
            t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            distances.append(np.linalg.norm(p - a - t * (b - a)))
        assert min(distances) < 1e-9


def test_dense_paths_are_thinned_within_tolerance_before_timing():
    limits = Limits(np.full(6, 1.0), np.full(6, 2.0), np.full(6, 10.0))
    arc = np.array([[np.cos(a), np.sin(a), 0, 0, 0, 0] for a in np.linspace(0, 1.5, 110)])
    exact = time_parameterize(arc, limits)
    thinned = time_parameterize(arc, limits, tolerance=1e-2)
    assert len(thinned.waypoints) < 15 and thinned.duration < exact.duration / 3
    check_limits(thinned, limits)
    radius = np.linalg.norm(thinned.positions[:, :2], axis=1)
    assert np.all(radius >= 1 - 1e-2 - 1e-9) and np.all(radius <= 1 + 1e-9)  # within tolerance of the arc
    line = np.linspace(np.zeros(6), np.array([1.0, 0.5, 0, 0, 0, 0]), 101)
    assert len(time_parameterize(line, limits, tolerance=1e-6).waypoints) == 2  # collinear: one segment


def test_optimisation_planner_meets_the_drawing_constraints(cell):
    robot, world = cell
    pen_tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.10]))  # the pen sticks out 10 cm past the tcp
    robot.add_tool_frame("pen_tip", pen_tip * pin.SE3(np.diag([1.0, -1.0, -1.0]), np.zeros(3)))
    points = np.array([[0.30, y, 0.05] for y in np.linspace(-0.02, 0.02, 5)])
    normals = np.tile([0.0, 0.2, 1.0], (5, 1))  # a surface tilted about x
    start = solve_ik(robot, pin.SE3(DOWN, points[0] + [0, 0, 0.10]), seed=HOME).q
    tolerances = DrawingTolerances(position=0.5e-3, angle=np.radians(10), clearance=0.002)
    result = optimize_drawing_path(robot, points, normals, start, "pen_tip", world=world, tolerances=tolerances)
    assert result.success, result.detail
    for q, point, normal in zip(result.configurations, points, normals):
        tip = robot.fk(q, "pen_tip")
        assert np.linalg.norm(tip.translation - point) <= 0.5e-3 + 1e-6
        assert tip.rotation[:, 2] @ normal / np.linalg.norm(normal) >= np.cos(np.radians(10)) - 1e-6
        assert world.distance(q, scene_only=True)[0] >= 0.002 - 1e-5
    steps = np.abs(np.diff(result.configurations, axis=0)).sum(axis=1)
    assert np.all(steps < 0.2)  # nearest configuration to the previous one: small joint motion


def test_a_free_straight_segment_is_returned_without_sampling(cell):
    robot, world = cell
    start = hand_at(robot, world, [0.35, 0.05, 0.15])
    goal = hand_at(robot, world, [0.35, -0.05, 0.20])
    plan = plan_motion(world, start, goal)
    assert plan.success and plan.detail == "direct" and len(plan.path) == 2


def test_optimisation_planner_reports_a_clearance_it_cannot_keep(cell):
    robot, world = cell
    robot.add_tool_frame("pen_tip", pin.SE3(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.10])))
    point = np.array([[0.30, 0.0, 0.05]])
    start = solve_ik(robot, pin.SE3(DOWN, point[0] + [0, 0, 0.10]), seed=HOME).q
    result = optimize_drawing_path(
        robot,
        point,
        np.array([[0.0, 0.0, 1.0]]),
        start,
        "pen_tip",
        world=world,
        tolerances=DrawingTolerances(clearance=0.5),
    )
    assert not result.success and result.failed_index == 0 and "clearance" in result.detail
