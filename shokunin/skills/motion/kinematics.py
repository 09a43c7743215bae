"""Numerical inverse kinematics on Pinocchio: damped least squares within the joint limits.

:func:`solve_ik` finds a configuration that puts a tool frame at a target pose. It starts from a
seed (the previous solution along a path, or the current configuration), then from random
configurations; it can leave the rotation about the tool's z axis free, since a pen or a wire is
symmetric about its axis and fixing that rotation throws solutions away. A failed result says why:
``unreachable`` (no configuration was found that reaches the pose), ``joint_limits`` (the
solver reached it only outside the limits; another in-limits solution may still exist) or
``collision`` (every solution found collides).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from shokunin import lazy
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.robot import Robot

pin = lazy.load("pinocchio")


class IKReason(StrEnum):
    """Why an IK solution, or a path of them, ended: a string (messages and journals read it as such)."""

    OK = "ok"
    UNREACHABLE = "unreachable"  # no configuration found reaches the pose
    JOINT_LIMITS = "joint_limits"  # reached only outside the limits
    COLLISION = "collision"  # every solution found collides
    DISCONTINUITY = "discontinuity"  # along a path: a joint step larger than allowed
    INFEASIBLE = "infeasible"  # along the optimisation planner's path: a constraint not met


@dataclass(frozen=True)
class IKOptions:
    """Tolerances (m, rad) and effort of the solver."""

    position_tolerance: float = 1e-4
    rotation_tolerance: float = 1e-3
    max_iterations: int = 80
    restarts: int = 8  # random restarts after the seed
    damping: float = 1e-6
    max_step: float = 0.5  # largest joint change per iteration, rad
    free_axis: bool = False  # leave rotation about the tool z axis free


@dataclass(frozen=True)
class IKResult:
    success: bool
    q: np.ndarray | None  # the solution; for a failure the closest attempt
    reason: IKReason  # ok, unreachable, joint_limits or collision
    position_error: float  # m
    rotation_error: float  # rad (the angle between the tool axes when free_axis)
    iterations: int  # over all attempts
    detail: str = ""  # the colliding pair, for a collision


def pose_error(
    robot: Robot, q: np.ndarray, target: pin.SE3, frame: str = "tcp", free_axis: bool = False
) -> tuple[float, float]:
    """Position (m) and rotation (rad) error of ``frame`` at ``q`` against ``target``."""
    current = robot.fk(q, frame)
    position = float(np.linalg.norm(current.translation - target.translation))
    if free_axis:
        cosine = float(np.clip(current.rotation[:, 2] @ target.rotation[:, 2], -1.0, 1.0))
        return position, float(np.arccos(cosine))
    return position, float(np.linalg.norm(pin.log3(current.rotation.T @ target.rotation)))


def _descend(robot: Robot, fid: int, target: pin.SE3, q: np.ndarray, options: IKOptions, clamp: bool):
    """One damped-least-squares descent; returns (q, converged, iterations, position error,
    rotation error) — the errors of the returned ``q`` when it converged."""
    model, data = robot.model, robot.data
    rows = 5 if options.free_axis else 6
    damping = options.damping * np.eye(rows)
    position_tolerance2, rotation_tolerance2 = options.position_tolerance**2, options.rotation_tolerance**2
    q = q.copy()
    for iteration in range(1, options.max_iterations + 1):
        pin.computeJointJacobians(model, data, q)
        current = pin.updateFramePlacement(model, data, fid)
        to_target = current.actInv(target)
        error = pin.log6(to_target).vector[:rows]  # in the tool frame; [5] is the spin about z
        # d(error)/dq = -Jlog6(to_target^-1) J_local, so the Gauss-Newton step below moves towards 0.
        position_error2 = error[:3] @ error[:3]
        rotation_error2 = error[3:] @ error[3:]
        if position_error2 < position_tolerance2 and rotation_error2 < rotation_tolerance2:
            return q, True, iteration, float(np.sqrt(position_error2)), float(np.sqrt(rotation_error2))
        jacobian = (pin.Jlog6(to_target.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL))[:rows]
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error)
        largest = np.max(np.abs(step))
        if largest > options.max_step:
            step *= options.max_step / largest
        q = pin.integrate(model, q, step)
        if clamp:
            np.clip(q, robot.lower, robot.upper, out=q)
    return q, False, options.max_iterations, float(np.sqrt(position_error2)), float(np.sqrt(rotation_error2))


def _random_configurations(robot: Robot, rng: np.random.Generator | None):
    """Random configurations within the limits, from ``rng`` or, without one, a fixed seed."""
    rng = rng if rng is not None else np.random.default_rng(0)
    while True:
        yield robot.random_configuration(rng)


def solve_ik(
    robot: Robot,
    target: pin.SE3,
    seed: np.ndarray | None = None,
    frame: str = "tcp",
    world: CollisionWorld | None = None,
    options: IKOptions = IKOptions(),
    rng: np.random.Generator | None = None,
) -> IKResult:
    """A collision-free configuration (when ``world`` is given) within limits reaching ``target``.
    The random restarts come from ``rng``; without one they are drawn the same on every call."""
    fid = robot.frame_id(frame)
    draws = _random_configurations(robot, rng)  # a generator is made only when a draw is needed (24 µs)
    first = np.clip(seed, robot.lower, robot.upper) if seed is not None else next(draws)
    restarts = itertools.islice(draws, options.restarts)
    iterations = 0
    collided: tuple[np.ndarray, str] | None = None
    best = (np.inf, first)
    for start in itertools.chain([first], restarts):
        q, converged, used, error, _ = _descend(robot, fid, target, start, options, clamp=True)
        iterations += used
        if converged:
            contact = world.collision(q) if world is not None else None
            if contact is None:
                return IKResult(
                    True, q, IKReason.OK, *pose_error(robot, q, target, frame, options.free_axis), iterations
                )
            collided = collided or (q, str(contact))
        elif error < best[0]:
            best = (error, q)
    if collided is not None:
        q, detail = collided
        return IKResult(
            False, q, IKReason.COLLISION, *pose_error(robot, q, target, frame, options.free_axis), iterations, detail
        )
    # Would the pose be reached without the limits? Then it is the limits, not the reach.
    q, converged, used, _, _ = _descend(robot, fid, target, first, options, clamp=False)
    iterations += used
    if converged and robot.within_limits(q) and (world is None or world.collision(q) is None):
        return IKResult(True, q, IKReason.OK, *pose_error(robot, q, target, frame, options.free_axis), iterations)
    reason = IKReason.JOINT_LIMITS if converged else IKReason.UNREACHABLE
    q = best[1]
    return IKResult(False, q, reason, *pose_error(robot, q, target, frame, options.free_axis), iterations)


def solve_ik_batch(
    robot: Robot,
    targets: list[pin.SE3],
    seeds: np.ndarray,
    frame: str = "tcp",
    options: IKOptions = IKOptions(),
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded descents for many targets at once (no restarts, no collisions): the same damped
    least squares as :func:`solve_ik`, its linear algebra batched over the targets.

    Returns the configurations (k × nq) and which of them converged within the limits.
    """
    model, data = robot.model, robot.data
    fid = robot.frame_id(frame)
    rows = 5 if options.free_axis else 6
    count = len(targets)
    q = np.clip(np.array(seeds, dtype=float), robot.lower, robot.upper)
    converged = np.zeros(count, dtype=bool)
    errors = np.zeros((count, rows))
    jacobians = np.zeros((count, rows, robot.nq))
    tolerance = np.array([options.position_tolerance] * 3 + [options.rotation_tolerance] * (rows - 3)) ** 2
    damping = options.damping * np.eye(rows)
    for _ in range(options.max_iterations):
        active = np.flatnonzero(~converged)
        if not len(active):
            break
        for k in active:
            pin.computeJointJacobians(model, data, q[k])
            to_target = pin.updateFramePlacement(model, data, fid).actInv(targets[k])
            errors[k] = pin.log6(to_target).vector[:rows]
            jacobians[k] = (pin.Jlog6(to_target.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL))[:rows]
        squared = errors[active] ** 2
        done = (squared[:, :3].sum(axis=1) < tolerance[0]) & (squared[:, 3:].sum(axis=1) < tolerance[-1])
        converged[active[done]] = True
        moving = active[~done]
        if not len(moving):
            break
        J = jacobians[moving]
        solved = np.linalg.solve(J @ J.transpose(0, 2, 1) + damping, errors[moving][:, :, None])
        step = (J.transpose(0, 2, 1) @ solved)[:, :, 0]
        largest = np.abs(step).max(axis=1, keepdims=True)
        step *= np.minimum(1.0, options.max_step / np.maximum(largest, 1e-12))
        if model.nq == model.nv:  # revolute and prismatic joints: integrating is adding
            q[moving] = np.clip(q[moving] + step, robot.lower, robot.upper)
        else:
            for k, v in zip(moving, step):
                q[k] = np.clip(pin.integrate(model, q[k], v), robot.lower, robot.upper)
    return q, converged
