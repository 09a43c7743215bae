"""The bend's result (thesis §5.5.2): the wire's final shape as the camera sees it against the
goal, the ICP RMSE between them; in a simulated cell, the true wire's beside it."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin.actions.bend.job import BendJob
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, geometry
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.bend.fitting import fit_rmse
from shokunin.skills.bend.wire_points import near_wire
from shokunin.skills.geometry.transforms import transformed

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
