"""Motion: sampling-based joint-space planning (OMPL) and tool paths followed by IK.

:func:`plan_motion` connects two configurations with OMPL's RRT-Connect (or RRT*) through the
collision world, then shortcuts and smooths the path. :func:`ik_sequence` follows a sequence of
tool poses, seeding each IK with the previous solution and refusing jumps (a discontinuity means
the arm would swing through another IK branch, not follow the path); :func:`cartesian_path` is
that for a straight tool motion, such as the bending workflow's pulling primitive.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from shokunin import lazy
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKOptions, IKReason, solve_ik
from shokunin.skills.motion.robot import Robot

pin = lazy.load("pinocchio")

PLANNERS = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar}
GOAL_BIAS = 0.2  # RRT*: how often the goal itself is sampled (RRT-Connect grows a tree from it)
ou.setLogLevel(ou.LOG_WARN)


def seed_planners(seed: int) -> None:
    """Seed OMPL's samplers, so that a run's plans repeat: planners made after this call draw the
    same states (OMPL warns when reseeded after its first sampler; here that is what is wanted)."""
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed + 1)  # OMPL reads a seed of 0 as "draw one"
    finally:
        ou.setLogLevel(ou.LOG_WARN)


class PlanReason(StrEnum):
    """Why :func:`plan_motion` ended: a string (journals and messages read it as such)."""

    OK = "ok"
    INVALID_START = "invalid_start"  # the start is outside the joint limits or in collision
    INVALID_GOAL = "invalid_goal"  # ... the goal
    TIMEOUT = "timeout"  # no path within the time limit
    CANCELLED = "cancelled"  # ``cancelled()`` became true


@dataclass(frozen=True)
class MotionPlan:
    success: bool
    path: np.ndarray  # waypoints, k × nq (empty on failure)
    reason: PlanReason
    planning_s: float
    detail: str = ""


def plan_motion(
    world: CollisionWorld,
    start: np.ndarray,
    goal: np.ndarray,
    planner: str = "rrtconnect",
    time_limit_s: float = 2.0,
    resolution: float = 0.02,
    step: float = 1.0,
    simplify: bool = True,
    verify_resolution: float = 0.005,
    try_direct: bool = True,
    cancelled: Callable[[], bool] | None = None,
) -> MotionPlan:
    """A collision-free joint path from ``start`` to ``goal``.

    ``resolution`` (rad) is the largest joint move between two checked states along an edge;
    ``step`` (rad) bounds how far the tree grows at once; a path is shortened by OMPL's vertex
    reduction and partial shortcuts, as many tries as it has states (a budget in steps, not
    seconds: the same plan on a loaded machine). Each edge is checked in one call
    (:class:`EdgeValidator`). Where ``verify_resolution`` is finer than ``resolution``, the
    result is checked again every ``verify_resolution`` rad; a path that fails is planned again.
    With ``try_direct`` the straight joint-space segment is checked first (at that resolution)
    and returned when free (``detail`` says ``direct``), without sampling.
    ``cancelled()`` (e.g. a halted action's ``cancel.is_set``) is asked at every step of
    OMPL's planner too, so that a halt ends the search within a step, not at ``time_limit_s``:
    the reason is then ``cancelled``.
    """
    robot = world.robot
    began = time.perf_counter()
    for invalid, q in ((PlanReason.INVALID_START, start), (PlanReason.INVALID_GOAL, goal)):
        if not robot.within_limits(q):
            return MotionPlan(
                False, np.empty((0, robot.nq)), invalid, time.perf_counter() - began, "outside joint limits"
            )
        contact = world.collision(q)
        if contact is not None:
            return MotionPlan(False, np.empty((0, robot.nq)), invalid, time.perf_counter() - began, str(contact))
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r} (known: {', '.join(PLANNERS)})")
    if try_direct and not world.any_in_collision(densify(np.array([start, goal]), verify_resolution)):
        return MotionPlan(True, np.array([start, goal]), PlanReason.OK, time.perf_counter() - began, "direct")
    n = robot.nq
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(robot.lower[i]))
        bounds.setHigh(i, float(robot.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    q = np.empty(n)

    def valid(state) -> bool:
        for i in range(n):
            q[i] = state[i]
        return not world.in_collision(q)  # a Python bool: OMPL's binding rejects numpy's

    setup.setStateValidityChecker(valid)
    info = setup.getSpaceInformation()
    info.setMotionValidator(EdgeValidator(info, world, resolution))
    a, b = space.allocState(), space.allocState()
    for i in range(n):
        a[i], b[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(a, b)
    chosen = PLANNERS[planner](info)
    chosen.setRange(step)
    if planner == "rrtstar":
        chosen.setGoalBias(GOAL_BIAS)
    setup.setPlanner(chosen)
    detail = ""
    while (left := time_limit_s - (time.perf_counter() - began)) > 0:
        stop = ob.timedPlannerTerminationCondition(left)
        if cancelled is not None:
            asked = ob.PlannerTerminationCondition(lambda: bool(cancelled()))  # a Python bool, as OMPL's binding needs
            stop = ob.plannerOrTerminationCondition(stop, asked)
        status = setup.solve(stop)
        if cancelled is not None and cancelled():
            return MotionPlan(False, np.empty((0, n)), PlanReason.CANCELLED, time.perf_counter() - began)
        if not setup.haveExactSolutionPath():
            return MotionPlan(False, np.empty((0, n)), PlanReason.TIMEOUT, time.perf_counter() - began, str(status))
        solution = setup.getSolutionPath()
        if simplify:
            shortener = og.PathSimplifier(info)
            shortener.reduceVertices(solution)
            shortener.partialShortcutPath(solution)
            shortener.reduceVertices(solution)
        path = np.array([[solution.getState(k)[i] for i in range(n)] for k in range(solution.getStateCount())])
        # Every edge was checked every ``resolution`` rad; a finer step is checked again before it is trusted.
        dense = densify(path, verify_resolution) if verify_resolution < resolution else path[:0]
        hits = np.flatnonzero(world.in_collision_batch(dense))
        if not len(hits):
            return MotionPlan(True, path, PlanReason.OK, time.perf_counter() - began)
        contact = world.collision(dense[hits[0]])
        detail = f"a path was refused by the dense re-check ({contact}); planning again"
        setup.clear()
    return MotionPlan(False, np.empty((0, n)), PlanReason.TIMEOUT, time.perf_counter() - began, detail)


class EdgeValidator(ob.MotionValidator):
    """Checks an edge in one call into pinocchio, not one Python call a state: the states no
    joint moves more than ``resolution`` between (``s1`` excluded: the planner checked it when
    it added it), the far end first and then by halving (where an edge into an obstacle hits
    soonest), stopping at the first collision."""

    def __init__(self, info: ob.SpaceInformation, world: CollisionWorld, resolution: float):
        super().__init__(info)
        self.world, self.resolution, self.n = world, resolution, world.robot.nq

    def checkMotion(self, s1, s2) -> bool:
        a = np.array([s1[i] for i in range(self.n)])
        b = np.array([s2[i] for i in range(self.n)])
        count = max(1, int(np.ceil(np.max(np.abs(b - a)) / self.resolution)))
        return not self.world.any_in_collision(a + np.outer(bisection_order(count) / count, b - a))


def bisection_order(count: int) -> np.ndarray:
    """1 … count, ``count`` first, then by the powers of two that divide each (coarse to fine)."""
    steps = np.arange(1, count + 1)
    twos = np.log2(steps & -steps).astype(int)  # how many times 2 divides each step
    twos[-1] = count.bit_length()
    return steps[np.argsort(-twos, kind="stable")]


def densify(path: np.ndarray, resolution: float) -> np.ndarray:
    """The path with states inserted so no joint moves more than ``resolution`` between two."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        count = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution)))
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, count + 1)[1:])
    return np.array(out)


def interpolate_pose(a: pin.SE3, b: pin.SE3, t: float) -> pin.SE3:
    """Straight-line translation and SLERP rotation between two poses, ``t`` in [0, 1]."""
    rotation = a.rotation @ pin.exp3(t * pin.log3(a.rotation.T @ b.rotation))
    return pin.SE3(rotation, (1 - t) * a.translation + t * b.translation)


@dataclass(frozen=True)
class PathResult:
    success: bool
    configurations: np.ndarray  # one per pose reached (all of them on success)
    failed_index: int  # -1 on success
    reason: IKReason
    detail: str = ""


def ik_sequence(
    robot: Robot,
    poses: list[pin.SE3],
    seed: np.ndarray,
    frame: str = "tcp",
    world: CollisionWorld | None = None,
    max_joint_step: float = 0.3,
    options: IKOptions = IKOptions(restarts=0),
) -> PathResult:
    """Configurations following ``poses`` in order, each IK seeded with the previous solution."""
    configurations, previous = [], np.asarray(seed, dtype=float)
    guess = previous
    for index, pose in enumerate(poses):
        ik = solve_ik(robot, pose, guess, frame=frame, world=world, options=options)
        if not ik.success:
            return PathResult(False, np.array(configurations), index, ik.reason, ik.detail)
        jump = float(np.max(np.abs(ik.q - previous)))
        if index > 0 and jump > max_joint_step:
            return PathResult(
                False, np.array(configurations), index, IKReason.DISCONTINUITY, f"joint step {jump:.3f} rad"
            )
        configurations.append(ik.q)
        guess = 2 * ik.q - previous if index > 0 else ik.q  # extrapolated along the path: fewer iterations
        previous = ik.q
    return PathResult(True, np.array(configurations), -1, IKReason.OK)


def cartesian_path(
    robot: Robot,
    start: pin.SE3,
    end: pin.SE3,
    seed: np.ndarray,
    step: float = 0.002,
    frame: str = "tcp",
    world: CollisionWorld | None = None,
    max_joint_step: float = 0.1,
    options: IKOptions = IKOptions(restarts=0),
) -> PathResult:
    """Follow the straight tool motion from ``start`` to ``end`` in steps of at most ``step`` m
    (and 2° of rotation), checking IK continuity (and collisions, with ``world``)."""
    distance = np.linalg.norm(end.translation - start.translation)
    angle = np.linalg.norm(pin.log3(start.rotation.T @ end.rotation))
    count = max(1, int(np.ceil(max(distance / step, angle / np.radians(2.0)) - 1e-9)))  # 0.15/0.002 is 75, not 76
    poses = [interpolate_pose(start, end, t) for t in np.linspace(0.0, 1.0, count + 1)]
    return ik_sequence(robot, poses, seed, frame, world, max_joint_step, options)
