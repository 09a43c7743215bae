"""The plug-in's nodes. Each is a registered class with static ports and a docstring: the loader
checks a tree's use of them, ``shokunin nodes`` lists them."""

from __future__ import annotations

from shokunin.runtime import Action, Condition, In, InOut, Status, register


@register
class BatteryAbove(Condition):
    """SUCCESS while the battery's charge is above ``threshold`` (a share, 0–1)."""

    PORTS = (
        In("charge", float, doc="the battery's charge, 0–1"),
        In("threshold", float, 0.5, "the least charge to go on"),
    )

    def check(self) -> bool:
        return self.get("charge") > self.get("threshold")


@register
class Charge(Action):
    """Charge the battery by ``rate`` per second of the run's clock until it is full: RUNNING
    meanwhile, then SUCCESS."""

    PORTS = (
        InOut("charge", float, doc="the battery's charge, 0–1"),
        In("rate", float, 0.25, "charge gained per second"),
    )

    def initialise(self) -> None:
        self.last = self.context.clock()

    def update(self) -> Status:
        now = self.context.clock()
        charge = min(1.0, self.get("charge") + self.get("rate") * (now - self.last))
        self.last = now
        self.set("charge", charge)
        if charge < 1.0:
            self.context.wake_at(now + 0.1)  # a tick soon, whatever the tick rate
            return Status.RUNNING
        return Status.SUCCESS
