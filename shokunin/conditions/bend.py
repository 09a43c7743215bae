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


@register
class PressedWire(Condition):
    """SUCCESS unless the press bent nothing: the roller turned more than ``past_touch_deg`` past
    where it should have touched the wire, yet the drive's torque stayed under
    ``min_torque_permille`` (what the gearbox's friction alone reads, a few ‰; a 2.9 mm steel
    wire's plastic moment reads about 50‰): the wire is not in the rollers. FAILURE says so,
    which ends the bend rather than go on with a bend that was never made."""

    PORTS = (
        In("reached_deg", float, doc="the roller angle the bend went to"),
        In("touch_deg", float, doc="where the roller should have touched the wire"),
        In("torque_permille", int, doc="the drive's most torque during the bend, ‰ of its rated"),
        In("past_touch_deg", float, 4.0, "degrees past the touch angle by which a wire in the rollers loads the drive"),
        In("min_torque_permille", int, 20, "a press that read less bent nothing"),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "past_touch_deg", 0.0, 90.0) + cls.check_range(
            ports, "min_torque_permille", 0, 1000
        )

    def check(self) -> bool:
        past = abs(self.get("reached_deg") - self.get("touch_deg"))
        torque, least = self.get("torque_permille"), self.get("min_torque_permille")
        if past <= self.get("past_touch_deg") or torque >= least:
            return True
        self.feedback_message = (
            f"the roller turned {past:.0f}° past where it touches the wire with {torque}‰ of the drive's torque "
            f"(under {least}‰): it pressed no wire, the wire is not in the rollers"
        )
        return False
