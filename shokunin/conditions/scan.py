"""The scan workflow's conditions: they read the blackboard only."""

from __future__ import annotations

from shokunin.runtime.node import Condition
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register


@register
class ScanDone(Condition):
    """SUCCESS when the views cover the plate, as ``stop`` judges it: by the stop rule on the
    cell's own data (``rule``: each of the last ``stop_rule.views`` views found at most
    ``stop_rule.max_new`` of its points new to the cloud; skills/scan/stopping.py), by the
    thesis's termination rule (``regions``, §4.5.3: every key region of S* holds more than
    ``min_count`` observed points), or, in a simulated cell, by the ground truth (``coverage``,
    the thesis's evaluation: ``coverage`` at least ``target``). On FAILURE its message says how
    far it is."""

    STOPS = ("rule", "regions", "coverage")
    PORTS = (
        In("stop", str, "rule", "rule (the cell's data), regions (the thesis's rule) or coverage (the ground truth)"),
        In("stop_rule", "shokunin.skills.scan.stopping.StopRule", None, "the rule's thresholds"),
        In("new_shares", list, None, "each merged view's share of points new to the cloud, in order"),
        In("regions", "shokunin.skills.scan.nbv.Regions", None, "S*'s key regions"),
        In("min_count", int, 20, "the thesis's rule: every region holds more observed points than this"),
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
        if self.get("stop") == "rule":
            rule, new = self.get("stop_rule"), self.get("new_shares")
            if rule is None or new is None:
                self.feedback_message = "stop: rule needs the stop rule and the views' new shares"
                return False
            last = ", ".join(f"{share:.3f}" for share in new[-rule.views :]) or "none"
            self.feedback_message = (
                f"the last {rule.views} view(s) found {last} new (stops when each is ≤ {rule.max_new})"
            )
            return rule.holds(new)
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
