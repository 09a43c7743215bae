"""The draw tree's recoveries (thesis Fig. 3.3, Algorithm 2): where to draw on after a slippage,
and dropping a grasp that cannot draw the strokes. Each writes a ``recovery`` journal event."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from py_trees.common import Status

from shokunin.actions.draw.common import StrokeJob
from shokunin.actions.figures import FIGURES, recovery
from shokunin.cell import cell_of
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing


@register
class ResumeAfterSlip(Action):
    """Where to draw on after a slippage. ``search`` (Algorithm 2): the drawing goes on from the
    failed point with the pen's orientations taken from the point :func:`drawing.resume_point`
    finds — ahead of the plan (``skip_forward``) or behind it (``skip_backward``) — so the
    stroke's poses are updated; ``lift`` (the appendix): the failed points are skipped, ``step``
    ahead (``skip_forward``); ``search-lift``: Algorithm 2, and the appendix's skip where it is
    trapped (the appendix's remark) — it finds nowhere to resume, or the pen slips again at a
    point it already resumed from. When no point qualifies the rest of the stroke is given up
    (``skip_rest``). Writes a ``recovery`` event; always SUCCESS: the tree re-plans."""

    STRATEGIES = ("search", "lift", "search-lift")

    PORTS = (
        InOut("stroke", StrokeJob, doc="the stroke; Algorithm 2 updates its poses"),
        In("slip", dict, doc="{kind, point, first (the motion's first point), force (world)}"),
        In(
            "strategy",
            str,
            "search-lift",
            "search (Algorithm 2), lift (skip ahead by `step` points), "
            "or search-lift (Algorithm 2, lift where it is trapped)",
        ),
        In("step", int, 5, "points skipped by the lift strategy"),
        InOut("progress", dict, {}, "stroke index -> next point to draw"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return cls.check_choice(ports, "strategy", cls.STRATEGIES)

    def update(self) -> Status:
        stroke, slip, strategy = self.get("stroke"), self.get("slip"), self.get("strategy")
        kind, failed = slip["kind"], int(slip["point"])
        lift = strategy == "lift"
        resume = (
            None
            if lift
            else drawing.resume_point(kind, failed, stroke.poses, np.asarray(slip["force"]), first=slip["first"])
        )
        if strategy == "search-lift" and (resume is None or failed in stroke.searched_from):
            lift = True
        if lift:
            resume = drawing.skip_point(failed, len(stroke.poses), self.get("step"))
        progress = dict(self.get("progress"))
        if resume is None:
            progress[stroke.index], skip = len(stroke.poses), "skip_rest"
        elif lift:
            progress[stroke.index], skip = resume, "skip_forward"
        else:  # on from the failed point, the pen turned as at the point found
            progress[stroke.index], skip = failed, "skip_forward" if resume > failed else "skip_backward"
            self.set(
                "stroke",
                replace(
                    stroke,
                    poses=drawing.resumed_poses(stroke.poses, failed, resume),
                    searched_from=(*stroke.searched_from, failed),
                ),
            )
        self.set("progress", progress)
        recovery(
            self,
            skip,
            slip=kind,
            stroke=stroke.index,
            failed_point=failed,
            resume_point=resume,
            strategy="lift" if lift else "search",
            force_n=[round(f, 2) for f in slip["force"]],
        )
        return Status.SUCCESS


@register
class InvalidateGrasp(Action):
    """Regrasp (Fig. 3.3): drop the grasp in use from ``grasps`` and write a ``regrasp``
    recovery event; FAILURE when none is left (the pen must be put down and picked again). A
    failure that comes again with nothing changed — the same node and message, no motion of the
    arm finished since (a pick and a return that bring it home again are a change), the arm
    within 1 mrad of where it stood, the gripper holding what it held — is not the grasp's, so
    no other grasp helps: it drops them all, writes why to ``stuck`` and fails naming the
    failure."""

    PORTS = (
        InOut("grasps", list, doc="common grasps, the one in use first"),
        In("reason", str, "", "why, for the journal"),
        Out("stuck", str, "why the regrasps gave up: a failure came again with nothing changed"),
        FIGURES,
    )

    def __init__(self, name: str):
        super().__init__(name)
        self.last: tuple | None = None  # the last regrasp's failure, and the arm and gripper then

    def setup(self, **kwargs) -> None:
        self.bus = cell_of(self).bus
        self.bus.state("arm")  # subscribe now: the first regrasp finds the states
        self.bus.state("gripper")

    def update(self) -> Status:
        arm, gripper = self.bus.state("arm"), self.bus.state("gripper")
        now = (  # what failed, what the fingers hold, the last motion the arm finished, and where it stands
            self.context.last_failure,
            gripper.message.get("holding") if gripper else None,
            arm.message["done"] if arm else None,
            arm.message["q"] if arm else None,
        )
        last, self.last = self.last, now
        failed = now[0]
        if failed and last and last[:3] == now[:3] and unmoved(last[3], now[3]):
            self.set("grasps", [])
            self.set("stuck", failed[1])
            self.feedback_message = f"{failed[1]}, again with nothing changed: no other grasp helps"
            return Status.FAILURE
        grasps = list(self.get("grasps"))
        dropped = grasps.pop(0) if grasps else None
        self.set("grasps", grasps)
        recovery(
            self, "regrasp", grasp=dropped.grasp.name if dropped else None, left=len(grasps), reason=self.get("reason")
        )
        return Status.SUCCESS if grasps else Status.FAILURE


def unmoved(before: list[float] | None, after: list[float] | None) -> bool:
    """Whether the arm stands where it stood: every joint within 1 mrad (the arm driver's start tolerance)."""
    return before is not None and after is not None and np.allclose(before, after, atol=1e-3)
