"""Scoring the drawing (thesis Fig. 3.22): the pen tip's true trace against the goal."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing


@register
class ScoreDrawing(CellAction):
    """The result figures (Fig. 3.22): the true trace the pen tip drew (the simulation's
    ground truth) against the goal — its length, the share of the goal drawn within 2 mm, the
    registration fitness and RMSE — written to the ``result`` event; FAILURE when less than
    ``min_coverage`` of the goal was drawn (strokes given up after slippage count as done)."""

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
        if score.coverage < inputs["min_coverage"]:
            self.feedback_message = f"drew {score.coverage:.0%} of the goal (need {inputs['min_coverage']:.0%})"
            return False
        return True
