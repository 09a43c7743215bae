"""Scoring the drawing (thesis Fig. 3.22): the pen tip's true trace against the goal."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, geometry
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing


@register
class ScoreDrawing(CellAction):
    """The result figures (Fig. 3.22): the true trace the pen tip drew (the simulation's
    ground truth) against the goal — its length, the share of the goal drawn within 2 mm, the
    registration fitness and RMSE — written to the ``result`` event; FAILURE when less than
    ``min_coverage`` of the goal was drawn (strokes given up after slippage count as done). The
    journal's ``geometry`` event shows the goal, the trace and the true surface in 3D."""

    PORTS = (
        In("goal", list, doc="the mapped strokes (world points)"),
        In("tolerance", float, 0.002, "m"),
        In("min_coverage", float, 0.5, "FAILURE when less of the goal than this was drawn"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        trace = np.asarray(self.bus.request("ft", "trace", {"clear": True})["points"]).reshape(-1, 3)
        score = drawing.score_trace(trace, inputs["goal"], inputs["tolerance"])
        self.measured.set(
            goal_length_mm=round(score.goal_length * 1e3, 1),
            drawn_length_mm=round(score.drawn_length * 1e3, 1),
            coverage=round(score.coverage, 3),
            trace_fitness=round(score.fitness, 3),
            trace_rmse_mm=round(score.rmse * 1e3, 3),
            trace_points=len(trace),
        )
        self.note("geometry", **self.picture(inputs["goal"], trace, score))
        if score.coverage < inputs["min_coverage"]:
            self.feedback_message = f"drew {score.coverage:.0%} of the goal (need {inputs['min_coverage']:.0%})"
            return False
        return True

    def picture(self, goal: list, trace: np.ndarray, score: drawing.TraceScore) -> dict[str, Any]:
        """The goal's strokes, the true trace and the surface where it truly is (the scene's
        where the drivers are not embedded) in 3D."""
        from shokunin.skills.geometry.meshes import placed, shape_mesh

        world = self.cell.simulated_world()
        surface = world.surface if world is not None else self.scene.surface
        meshes = {"surface": placed(shape_mesh(surface.shape), surface.pose)} if surface is not None else {}
        return geometry(
            "the goal and the pen's true trace on the surface",
            lines={"goal": [np.asarray(stroke) for stroke in goal]},
            points={"true trace (sim)": trace},
            meshes=meshes,
            figures={"coverage": round(score.coverage, 3), "trace_rmse_mm": round(score.rmse * 1e3, 3)},
        )
