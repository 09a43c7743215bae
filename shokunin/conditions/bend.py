"""The bend workflow's conditions: they read the blackboard only."""

from __future__ import annotations

from shokunin.runtime.node import Condition
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register


@register
class SecondPressDue(Condition):
    """The two-time first bend (§5.4.3): SUCCESS when this bend was pressed without a model and the
    model now has one, so it is pressed again to the corrected angle."""

    PORTS = (
        In("unmodelled", bool, doc="the bend was pressed without a model"),
        In("springback", "shokunin.skills.bend.springback.SpringbackModel", doc="the springback model"),
    )

    def check(self) -> bool:
        return bool(self.get("unmodelled") and self.get("springback").ready)


@register
class RePoseHelps(Condition):
    """Active measurement (beyond the thesis, §5.6): SUCCESS when ``active`` and the springback
    was not seen because the capture after release missed the wire, which a view from elsewhere
    may see (the pressed state is gone once the roller let go)."""

    PORTS = (
        In(
            "measurement",
            "shokunin.skills.bend.springback.SpringbackMeasurement",
            doc="the springback seen, or why not",
        ),
        In("active", bool, True, "re-pose the wire for another view before skipping the update"),
    )

    def check(self) -> bool:
        return bool(self.get("active")) and self.get("measurement").reason.startswith("released cloud")
