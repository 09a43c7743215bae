"""What the bend tree knows of its work: the goal, the bending set fitted to it, the plan, and the
wire as the plan has it at each step: the shape it should have, where it lies in the world for
the hand's pose, the roller angle at which the bending roller touches it. Shared by the bend
workflow's actions through the blackboard entry ``job``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shokunin import lazy

pin = lazy.load("pinocchio")

GENERATED = ("pentagon", "polygon3d", "curve3d", "helix", "spiral")  # shokunin.skills.bend.goals, by name
SHIPPED = ("triangle", "hook", "heart", "chair")  # curve files in shokunin/data/shapes (scripts/make_shapes.py)
SHAPES = GENERATED + SHIPPED
SEAT_REACH = 0.05  # m either side of a bend: the stretch of wire seen to seat it in the rollers, at most ...
SEAT_MARGIN = 0.003  # m: ... and this far from the arcs either side of it, and from the fingers
SEGMENT = (0.008, 0.1)  # m past a bend's arc: the straight stretch its springback is measured on, at most


def goal_curve(shape: str):
    """The goal's dense points (m, k × 3): a named shape (one made by code or a shipped curve
    file), or a curve file of k × 3 points in mm (:func:`~shokunin.skills.bend.curve.read_curve`).
    ValueError naming what is wrong."""
    from shokunin.skills.bend import goals
    from shokunin.skills.bend.parameters import resample

    named = {
        "pentagon": goals.pentagon,
        "polygon3d": goals.polygon_3d,
        "curve3d": lambda: goals.random_spline(0),
        "helix": goals.helix,
        "spiral": goals.spiral,
    }
    if shape in named:
        return named[shape]()
    return resample(goal_file(shipped_file(shape) if shape in SHIPPED else shape), goals.DENSE_STEP)


def shipped_file(shape: str) -> str:
    """The path of a shipped shape's curve file."""
    return str(Path(__file__).resolve().parents[2] / "data" / "shapes" / f"{shape}.csv")


def goal_file(shape: str):
    """The curve of a goal given as a file (m, k × 3, as written: not resampled); ValueError
    naming what is wrong, a mistyped shape name included. NumPy alone: the load reads it."""
    from shokunin.skills.bend.curve import read_curve

    if not Path(shape).suffix:
        raise ValueError(f"shape {shape!r} is neither one of {', '.join(SHAPES)} nor a .npy, .csv or .txt file")
    return read_curve(shape)


@dataclass
class BendJob:
    """The goal (dense points, its own frame), the bending set fitted to it with the handle and
    the wire's whole length, the cell it was planned in and its plan; the bends made so far."""

    goal: np.ndarray
    bending: object  # shokunin.skills.bend.wire.BendingSet
    cell: object  # shokunin.skills.bend.motion.BendingCell, around the detected machine
    plan: object  # shokunin.skills.bend.motion.BendPlan
    done: list[int] = field(default_factory=list)  # bends made, in order
    invalid: dict = field(default_factory=dict)  # prefixes whose motion failed when run, and why

    @property
    def steps(self) -> list[int]:
        return list(range(len(self.bending.bends)))

    def bend_at(self, step: int) -> int:
        """The bend made at ``step`` of the order."""
        return self.plan.order[step]

    def shape(self, prefix) -> object:
        """The wire as planned after the bends of ``prefix``, in that order."""
        from shokunin.skills.bend.sequence import PLAN_STEP
        from shokunin.skills.bend.wire import Wire

        bending = self.bending
        wire = Wire.straight(bending.length, PLAN_STEP, bending.start, bending.frame)
        rolls = bending.rolls()
        for index in prefix:
            bend = bending.bends[index]
            wire = wire.bent(bend.position, bend.angle, rolls[index], bending.radius)
        return wire

    def touch(self, step: int) -> float:
        """The roller angle (rad) at which the bending roller touches the wire at ``step``, as
        the plan has the wire then."""
        index = self.bend_at(step)
        bend = self.bending.bends[index]
        found = self.cell.bender.check(
            self.shape(self.plan.order[:step]), bend.position, bend.angle, self.bending.rolls()[index]
        )
        return found.start_angle if np.isfinite(found.start_angle) else self.cell.bender.straight_start_angle()

    def wire_in_world(self, tcp: pin.SE3) -> pin.SE3:
        """The plan's wire frame in the world with the hand at ``tcp``: where the goal's points lie."""
        from shokunin.skills.bend.motion import HOLD

        bending = self.bending
        hold_in_wire = pin.SE3(bending.frame, bending.start + HOLD * bending.frame[:, 1])
        return tcp * self.plan.grasp.plan.grasp.object_T_tcp.inverse() * hold_in_wire.inverse()

    def stretch(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """The straight stretch of wire that lies in the rollers at ``step``, as the plan has the
        wire then (plan's wire frame): from ``SEAT_MARGIN`` past the arc of the bend made
        nearest it on the hand's side (or past the fingers) to as far before the next arc beyond
        it, ``SEAT_REACH`` either side of the bend at most; and the rest of the wire."""
        from shokunin.skills.bend.motion import FINGER_ZONE, HOLD

        index = self.bend_at(step)
        bend, radius = self.bending.bends[index], self.bending.radius
        made = [self.bending.bends[i] for i in self.plan.order[:step]]
        wire = self.shape(self.plan.order[:step])
        ends = [b.position + b.angle * radius for b in made if b.position < bend.position]
        starts = [b.position for b in made if b.position > bend.position]
        low = max([HOLD + FINGER_ZONE, bend.position - SEAT_REACH] + ends) + SEAT_MARGIN
        high = min([wire.s[-1], bend.position + SEAT_REACH] + starts) - SEAT_MARGIN
        keep = (wire.s >= low) & (wire.s <= high)
        return wire.points[keep], wire.points[~keep]

    def segment(self, step: int, wrapped: float) -> tuple[np.ndarray, np.ndarray]:
        """The straight stretch of wire past the bend of ``step`` (from SEGMENT[0] past its arc to
        the next bend made before it, SEGMENT[1] at most: a bend still to come is not there yet),
        as the plan has it wrapped to ``wrapped`` rad, in the plan's wire frame: the primitive its
        springback is measured on (the bends beyond were made as they were, not as planned); and
        the rest of the wire."""
        index = self.bend_at(step)
        bend = self.bending.bends[index]
        radius = self.bending.radius
        made = self.plan.order[:step]
        wire = self.shape(made).bent(bend.position, wrapped, self.bending.rolls()[index], radius)
        end = bend.position + wrapped * radius
        beyond = [self.bending.bends[i].position for i in made if self.bending.bends[i].position > end]
        stop = min(beyond + [end + SEGMENT[1]])
        keep = (wire.s >= end + SEGMENT[0]) & (wire.s <= stop)
        return wire.points[keep], wire.points[(wire.s < end + SEGMENT[0] / 2) | (wire.s > stop)]
