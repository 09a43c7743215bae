"""Grasps of a wire and their force rating (thesis §5.4.2, eq. 5.5, Fig. 5.12).

The pre-annotated grasps sit on a *wire primitive*: a frame at the holding point, y along the
wire, x and z across it (the wire's material frame). A parallel gripper closes across the wire
(the tcp's y, at a rotation about the wire), and approaches it from any direction square to that:
from along the wire (0°) over square to it (90°) to against it (180°). 13 approach angles × 24
rotations × the hand turned over is the thesis's 624 grasps (docs/reference.md).

While the machine bends, the rollers' friction pulls the wire along the die's tangent t̂_d, and
the hand holding it bears that load. :func:`bearable_force` is eq. 5.5 at the configurations
IK gave: the largest force along t̂_d whose joint torques τ = Jᵀ f (statics; link weights and
friction ignored, as in the thesis) stay within the arm's torque limits, a linear programme in
SciPy. A common grasp is rated by the least it bears over the sequence's bending poses (Fig.
5.12's "local min"), which is the one programme over all the poses' constraints; the best rated
is planned first.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog

from shokunin.skills.motion.grasps import Grasp, GraspPlan
from shokunin.skills.motion.robot import Robot

APPROACH_STEP = np.radians(15.0)
ROTATION_STEP = np.radians(15.0)


def wire_grasps(
    diameter: float, approach_step: float = APPROACH_STEP, rotation_step: float = ROTATION_STEP, flips: bool = True
) -> list[Grasp]:
    """Grasps of a wire of ``diameter`` m in its primitive's frame (origin at the holding point,
    y along the wire): approach angles 0…π from the wire's +y, rotations of the closing direction
    about the wire over a full turn, each also with the hand turned over."""
    grasps = []
    approaches = np.arange(0.0, np.pi + 1e-9, approach_step)
    rotations = np.arange(0.0, 2 * np.pi - 1e-9, rotation_step)
    along = np.array([0.0, 1.0, 0.0])
    for rotation in rotations:
        closing = np.array([np.cos(rotation), 0.0, np.sin(rotation)])  # tcp y: across the wire
        side = np.cross(along, closing)
        for approach in approaches:
            z = np.cos(approach) * along + np.sin(approach) * side  # tcp z: from the hand towards the wire
            frame = np.column_stack([np.cross(closing, z), closing, z])
            for flipped in (False, True) if flips else (False,):
                turned = frame @ np.diag([-1.0, -1.0, 1.0]) if flipped else frame
                name = f"a{np.degrees(approach):03.0f}_r{np.degrees(rotation):03.0f}{'_flip' if flipped else ''}"
                grasps.append(Grasp(name, pin.SE3(turned, np.zeros(3)), diameter))
    return grasps


def bearable_force(
    jacobians: Sequence[np.ndarray], directions: Sequence[np.ndarray], lower: np.ndarray, upper: np.ndarray
) -> float:
    """The largest load (N) the arm holds at every one of its configurations, given by the
    tool's ``jacobians`` (linear rows, 3 × n, world axes), each along its unit ``directions``
    (world), within the joint torque limits ``lower`` … ``upper`` (N·m).

    At a configuration the arm holds the load f = α t̂ by applying −f, with joint torques
    τ = −α Jᵀ t̂ (eq. 5.5c): maximise α subject to lower ≤ τ ≤ upper at every configuration
    (eq. 5.5a, d), one linear programme whose answer is the least over the configurations.
    """
    torque_per_newton = np.concatenate(
        [-(np.asarray(j, dtype=float).T @ np.asarray(t, dtype=float)) for j, t in zip(jacobians, directions)]
    )
    count = len(torque_per_newton) // len(lower)
    found = linprog(
        c=[-1.0],
        A_ub=np.concatenate([torque_per_newton, -torque_per_newton])[:, None],
        b_ub=np.concatenate([np.tile(upper, count), -np.tile(lower, count)]),
        bounds=[(0.0, None)],
    )
    if found.status == 3:  # no joint feels the load: the arm bears any force that way
        return np.inf
    if not found.success:
        raise ValueError(f"the force rating failed: {found.message}")
    return float(found.x[0])


@dataclass
class RatedGrasp:
    """A common grasp and the load (N) along the die's tangent it bears at all its bending
    poses: the least over them (Fig. 5.12's local min), what the grasp is rated by."""

    plan: GraspPlan
    force: float


def rate_grasps(robot: Robot, plans: list[GraspPlan], directions: list[np.ndarray]) -> list[RatedGrasp]:
    """Each common grasp rated by the load it bears along each pose's die tangent
    ``directions[k]`` (world), best rated first."""
    lower, upper = -robot.effort_limit, robot.effort_limit
    rated = [
        RatedGrasp(plan, bearable_force([robot.jacobian(q)[:3] for q in plan.configurations], directions, lower, upper))
        for plan in plans
    ]
    rated.sort(key=lambda grasp: -grasp.force)
    return rated
