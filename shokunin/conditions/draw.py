"""The draw workflow's conditions: they read the blackboard and the bus's state cache only."""

from __future__ import annotations

from shokunin.actions.draw.common import StrokeJob
from shokunin.cell import cell_of
from shokunin.runtime.node import Condition
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register


@register
class Slipped(Condition):
    """SUCCESS when the last stroke stopped on a slippage (``slip`` set by DrawStroke), of
    ``kind`` where one is given: only an in-hand slip moves the pen in the fingers."""

    KINDS = ("lost_surface", "in_hand_slip", "blocked")

    PORTS = (
        In("slip", object, doc="DrawStroke's slip entry"),
        In("kind", str, "", "the slippage's kind: lost_surface, in_hand_slip or blocked; empty: any"),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        kind = ports.get("kind")
        return [] if kind is not None and kind.literal == "" else cls.check_choice(ports, "kind", cls.KINDS)

    def check(self) -> bool:
        slip = self.get("slip", default=None)
        return slip is not None and self.get("kind") in ("", slip["kind"])


@register
class StrokeDrawn(Condition):
    """SUCCESS when ``progress`` has reached the stroke's end: drawn, or its rest given up after
    a slippage (``skip_rest``)."""

    PORTS = (
        In("stroke", StrokeJob, doc="the stroke"),
        In("progress", dict, {}, "stroke index -> next point to draw"),
    )

    def check(self) -> bool:
        stroke = self.get("stroke")
        return self.get("progress").get(stroke.index, 0) >= len(stroke.poses)


@register
class HoldingPen(Condition):
    """SUCCESS when the gripper's last state says it holds a pen (``pen``: that one)."""

    PORTS = (In("pen", str, "", "the pen that must be held; empty: any"),)

    def setup(self, **kwargs) -> None:
        self.bus = cell_of(self).bus
        self.bus.state("gripper")  # subscribe now: the first tick finds a state

    def check(self) -> bool:
        latest = self.bus.state("gripper")
        held = latest.message.get("holding") if latest is not None else None
        return held is not None and self.get("pen") in ("", held)


@register
class GraspsLeft(Condition):
    """SUCCESS while there is a common grasp left to try (``grasps`` not empty)."""

    PORTS = (In("grasps", list, doc="common grasps, the one to use first"),)

    def check(self) -> bool:
        return bool(self.get("grasps", default=[]))


@register
class Stuck(Condition):
    """SUCCESS once the regrasps gave up (``stuck``, written by InvalidateGrasp): a failure came
    again with nothing changed, so reasoning the grasps anew would meet it once more."""

    PORTS = (In("stuck", str, "", "why the regrasps gave up; empty while they go on"),)

    def check(self) -> bool:
        return bool(self.get("stuck", default=""))
