"""The scan workflow's conditions: they read the blackboard only."""

from __future__ import annotations

from shokunin.runtime.node import Condition
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register


@register
class ScanDone(Condition):
    """SUCCESS when the views cover the plate: by the termination rule (``stop: rule``, §4.5.3:
    every key region of S* holds more than ``min_count`` observed points) or, in a simulated
    cell, by the ground truth (``stop: coverage``, the thesis's evaluation: ``coverage`` at least
    ``target``). On FAILURE its message says how far it is."""

    STOPS = ("rule", "coverage")
    PORTS = (
        In("stop", str, "rule", "rule (the termination rule) or coverage (the simulation's ground truth)"),
        In("regions", "shokunin.skills.scan.nbv.Regions", None, "S*'s key regions"),
        In("min_count", int, 20, "the rule: every region holds more observed points than this"),
        In("coverage", object, None, "the simulation's coverage (sim only)"),
        In("target", float, 0.95, "the coverage that counts as scanned"),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return (
            cls.check_choice(ports, "stop", cls.STOPS)
            + cls.check_range(ports, "min_count", 0)
            + cls.check_range(ports, "target", 0.0, 1.0, above=True)
        )

    def check(self) -> bool:
        if self.get("stop") == "coverage":
            coverage = self.get("coverage")
            if coverage is None:
                self.feedback_message = "stop: coverage needs a simulated cell (its ground truth)"
                return False
            self.feedback_message = f"coverage {coverage:.3f} < {self.get('target')}"
            return coverage >= self.get("target")
        regions = self.get("regions")
        least = int(regions.counts.min()) if regions is not None else 0
        self.feedback_message = f"the least confident region holds {least} points (needs > {self.get('min_count')})"
        return regions is not None and regions.complete(self.get("min_count"))


@register
class CandidatesLeft(Condition):
    """SUCCESS while there is a next configuration left to try (``candidates`` not empty)."""

    PORTS = (In("candidates", list, doc="Candidates, the one to try first"),)

    def check(self) -> bool:
        return bool(self.get("candidates", default=[]))
