"""The FK-based optimisation planner of the thesis's Chapter 3 appendix (eq. 3.6), on SciPy SLSQP.

The IK-based drawing planner holds the pen exactly along each surface normal, a strong condition
that leaves some strokes unsolvable. This planner relaxes it: at each drawing point it looks for
the configuration nearest to the previous one (3.6a) within the joint limits (3.6b) whose pen tip
is within ε of the point (3.6d), whose pen axis is within φ of the normal (3.6e) and whose arm and
pen keep a clearance ξ from the obstacles (3.6f; the pen tip may touch the drawn surface, which
the collision world is told to allow).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy

from shokunin import lazy
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKReason
from shokunin.skills.motion.planning import PathResult
from shokunin.skills.motion.robot import Robot

pin = lazy.load("pinocchio")


@dataclass(frozen=True)
class DrawingTolerances:
    position: float = 0.5e-3  # ε: pen tip to drawing point, m
    angle: float = np.radians(15.0)  # φ: pen axis to surface normal, rad
    clearance: float = 0.003  # ξ: arm and pen to obstacles, m
    max_iterations: int = 100


def optimize_drawing_path(
    robot: Robot,
    points: np.ndarray,
    normals: np.ndarray,
    seed: np.ndarray,
    tip_frame: str,
    world: CollisionWorld | None = None,
    tolerances: DrawingTolerances = DrawingTolerances(),
) -> PathResult:
    """Configurations drawing through ``points`` (k × 3, m) with the pen along ``normals``.

    ``tip_frame`` is the pen-tip frame (its z axis runs from the tip to the pen's end), added with
    :meth:`Robot.add_tool_frame`. Each point is solved from the previous solution.
    """
    fid = robot.frame_id(tip_frame)
    model, data = robot.model, robot.data
    bounds = list(zip(robot.lower, robot.upper))
    cos_limit = float(np.cos(tolerances.angle))
    configurations, previous = [], np.asarray(seed, dtype=float)

    def tip(q: np.ndarray) -> tuple[pin.SE3, np.ndarray]:
        pin.computeJointJacobians(model, data, q)
        pose = pin.updateFramePlacement(model, data, fid)
        return pose, pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)

    for index, (point, normal) in enumerate(zip(np.asarray(points, float), np.asarray(normals, float))):
        normal = normal / np.linalg.norm(normal)
        anchor = previous.copy()

        def reach(q, point=point):
            pose, _ = tip(q)
            offset = pose.translation - point
            return tolerances.position**2 - offset @ offset

        def reach_gradient(q, point=point):
            pose, jacobian = tip(q)
            return -2.0 * (pose.translation - point) @ jacobian[:3]

        def tilt(q, normal=normal):
            pose, _ = tip(q)
            return pose.rotation[:, 2] @ normal - cos_limit

        def tilt_gradient(q, normal=normal):
            pose, jacobian = tip(q)
            return np.cross(pose.rotation[:, 2], normal) @ jacobian[3:]

        constraints = [
            {"type": "ineq", "fun": reach, "jac": reach_gradient},
            {"type": "ineq", "fun": tilt, "jac": tilt_gradient},
        ]
        if world is not None:
            constraints.append(
                {"type": "ineq", "fun": lambda q: world.distance(q, scene_only=True)[0] - tolerances.clearance}
            )
        solution = scipy.optimize.minimize(
            lambda q, a=anchor: float((q - a) @ (q - a)),
            anchor,
            jac=lambda q, a=anchor: 2.0 * (q - a),
            bounds=bounds,
            constraints=constraints,
            method="SLSQP",
            options={"maxiter": tolerances.max_iterations, "ftol": 1e-10},
        )
        q = solution.x
        failed = [name for name, c in zip(("position", "angle", "clearance"), constraints) if c["fun"](q) < -1e-9]
        if failed:
            detail = f"{', '.join(failed)} not met ({solution.message})"
            return PathResult(False, np.array(configurations), index, IKReason.INFEASIBLE, detail)
        configurations.append(q)
        previous = q
    return PathResult(True, np.array(configurations), -1, IKReason.OK)
