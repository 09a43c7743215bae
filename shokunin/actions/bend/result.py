"""The bend's result (thesis §5.5.2): the wire's final shape as the camera sees it against the
goal, the ICP RMSE between them; in a simulated cell, the true wire's beside it."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.bend.bending import near_wire
from shokunin.actions.bend.job import BendJob
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, geometry
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.geometry.registration import icp, point_cloud
from shokunin.skills.geometry.transforms import pose_from_matrix, transformed

pin = lazy.load("pinocchio")

SHAPE_ICP = (0.02, 0.01, 0.005, 0.003)  # m: coarse to fine correspondence distances, fitting the goal to the wire
MATCHED = 0.003  # m: a goal point this near the wire after the fit is matched
GOAL_STEP = 0.001  # m between the goal's points fitted


@register
class FinalShape(CellAction):
    """Fit the goal's points by ICP to the bent wire's final capture (the machine's points
    dropped, as if seen with the hand where it stands), from where the plan says the wire lies:
    ``rmse_mm``, the thesis's measure (over every goal point), and the share of the goal the
    capture covers. In a simulated cell the result also carries ``rmse_mm_true_sim``, the goal
    fitted the same way to the true wire. The journal's ``geometry`` event shows the goal as
    fitted against the wire seen (and the true wire) in 3D."""

    PORTS = (
        In("job", BendJob, doc="the plan"),
        In("cloud", np.ndarray, doc="the final capture, world frame, less the machine's points"),
        Out("rmse_mm", float, "the ICP RMSE between the goal and the wire as seen, mm"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        job = inputs["job"]
        tcp = self.robot.fk(self.q(cancel))
        start = job.wire_in_world(tcp)
        goal = job.goal[:: max(1, round(GOAL_STEP / 1e-4))]
        planned = transformed(job.shape(job.done).points, start)
        seen = near_wire(inputs["cloud"], planned)
        rmse, covered, fitted = fit_rmse(goal, seen, start)
        self.measured.set(rmse_mm=round(rmse * 1e3, 3), goal_seen=round(covered, 3), wire_points=len(seen))
        lines = {"goal (fitted)": transformed(goal, fitted)}
        figures = {"rmse_mm": round(rmse * 1e3, 3)}
        world = self.cell.simulated_world()
        if world is not None and world.wire is not None:
            true = transformed(world.wire.shape.points, world.pose(world.wire.stock.name, tcp))
            figures["rmse_mm_true_sim"] = round(fit_rmse(goal, true, start)[0] * 1e3, 3)
            self.measured.set(rmse_mm_true_sim=figures["rmse_mm_true_sim"])
            lines["true wire (sim)"] = true
        picture = geometry(
            "the bent wire against the goal", lines=lines, points={"wire as seen": seen}, figures=figures
        )
        self.note("geometry", **picture)
        return {"rmse_mm": round(rmse * 1e3, 3)}


def fit_rmse(goal: np.ndarray, points: np.ndarray, start: pin.SE3) -> tuple[float, float, pin.SE3]:
    """The goal (its frame) fitted to ``points`` (world) by point-to-point ICP from ``start``,
    coarse to fine: the RMSE (m) of every goal point's distance to the nearest of ``points`` (a
    stretch bent wrong, or not seen, counts in full), the share within MATCHED, and the goal's
    fitted pose."""
    from scipy.spatial import cKDTree

    if len(points) < 10:
        raise RuntimeError(f"{len(points)} points of the wire seen: too few to fit the goal to")
    fitted = pose_from_matrix(icp(point_cloud(goal), point_cloud(points), SHAPE_ICP, start.homogeneous).transformation)
    distance = cKDTree(points).query(transformed(goal, fitted))[0]
    return float(np.sqrt(np.mean(distance**2))), float(np.mean(distance <= MATCHED)), fitted
