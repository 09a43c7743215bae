"""The draw workflow's conditions: they read the blackboard and the bus's state cache only."""

from __future__ import annotations

from ..node import Condition
from ..ports import In
from ..registry import register


@register
class Slipped(Condition):
    """SUCCESS when the last stroke stopped on a slippage (``slip`` set by DrawStroke)."""

    PORTS = (In("slip", object, doc="DrawStroke's slip entry"),)

    def check(self) -> bool:
        return self.get("slip", default=None) is not None


@register
class HoldingPen(Condition):
    """SUCCESS when the gripper's last state says it holds a pen (``pen``: that one)."""

    PORTS = (In("pen", str, "", "the pen that must be held; empty: any"),)

    def setup(self, **kwargs) -> None:
        self.context.bus.state("gripper")  # subscribe now: the first tick finds a state

    def check(self) -> bool:
        latest = self.context.bus.state("gripper")
        held = latest.message.get("holding") if latest is not None else None
        return held is not None and self.get("pen") in ("", held)


@register
class GraspsLeft(Condition):
    """SUCCESS while there is a common grasp left to try (``grasps`` not empty)."""

    PORTS = (In("grasps", list, doc="common grasps, the one to use first"),)

    def check(self) -> bool:
        return bool(self.get("grasps", default=[]))
