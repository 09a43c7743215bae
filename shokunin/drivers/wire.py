"""The simulation's true wire: bent by the bending roller where it lies in the machine, and
springing back by an amount no planner is told.

The wire is a :class:`~shokunin.skills.bend.wire.Wire` in its own frame (its start at the origin,
straight along +y), held in the hand at the true world's in-hand pose. At each step of the drive
the world tells it the bending roller's true angle and where it lies in the machine's frame
(:mod:`shokunin.skills.bend.bender`).

A press. The roller bends the wire only where the rollers hold it: its axis within ``GROOVE``
of the line between them (x = r_c + r_w, z = WIRE_HEIGHT, along +y) from the die to the centre
roller, running away from the hand. The bend starts where it leaves the centre roller (machine
y = 0), in the machine's horizontal plane. The roller first touches it at γ (where the wire lies,
:meth:`~shokunin.skills.bend.bender.Bender.start_angle`); at ψ ≥ γ it has wrapped it round the
centre roller to θ₀ + (ψ − γ), θ₀ being what an earlier press there left (the two-time first
bend presses the same bend twice). When the roller backs off, the wire springs back with it to
θ_max − δθ, δθ = a·θ_max + b + noise; once the roller is off it, the bend is made. While the
roller wraps the wire it bears the wire's plastic moment, σ_y d³ / 6 (:attr:`TrueWire.load`),
easing off linearly to nothing as the wire springs back with it: a roller that turns past where
it should touch with the wire out of the rollers bears nothing. While they wrap
it, the rollers pull the wire through towards the bend, ``DRAG`` a radian (the thesis's largest
error, §5.6): the arc forms that much nearer the hand, and the hand yields or the wire slides in
its fingers (:meth:`~shokunin.drivers.world.TrueWorld.turn_roller`).

a and b are hidden: drawn from the seed within ±``SPREAD`` of the material's (steel fitted to the
thesis's measurements, 4.9° at a 12.6° bend to 10.5° at 177.7°; aluminium to 3.8–5.9° at 72–90°:
docs/reference.md), with Gaussian noise of ``NOISE`` per bend. Taken in the fingers, the wire slides
up to ``GRIP_SLIP`` along itself (seeded), so it is held a little off where the plan held it.
Left out: the wire's own weight and stiffness while carried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.scene import WireStock
from shokunin.skills.bend.bender import WIRE_HEIGHT, Bender
from shokunin.skills.bend.wire import Wire
from shokunin.skills.geometry.transforms import transformed

pin = lazy.load("pinocchio")

SPRINGBACK = {  # material -> (a, b rad): the line the hidden one is drawn about
    "steel": (0.0339, np.radians(4.47)),
    "aluminium": (0.05, np.radians(0.8)),
}
YIELD_STRESS = {"steel": 350e6, "aluminium": 100e6}  # Pa: galvanised low-carbon steel wire; soft aluminium
SPREAD = 0.2  # the hidden a and b each lie within this share of the material's
NOISE = np.radians(0.3)  # rad, 1σ: a bend's springback about the hidden line
GROOVE = (
    0.002  # m: the wire within this of the rollers' line lies in the machine (the tapered rollers' tolerance, §5.6)
)
SAME_BEND = 0.001  # m: a press this near an earlier bend's arc along the wire presses that bend again
SAME_PLANE = np.radians(5.0)  # ... in a plane within this of its
SAMPLE_STEP = 5e-4  # m between the wire's samples
GRIP_SLIP = 0.003  # m: the most the wire slides along itself as the fingers close on it
# m of wire the rollers pull through towards the bend per radian they wrap it: a pentagon held
# fast slides 2.5 mm in all and still bends within 1.5 mm, as the thesis's did (§5.5.2; its 3.3 mm,
# §5.6, came from one pose that let the rollers pull the robot)
DRAG = 0.0005


@dataclass(frozen=True)
class TrueBend:
    """A bend the machine made: where along the wire (m) its arc starts, its plane (the roll of
    :meth:`Wire.bent`, rad), its angle now, how far the roller wrapped it and what it sprang back
    (rad)."""

    position: float
    roll: float
    angle: float
    pressed: float
    springback: float


@dataclass
class _Press:
    """A bend under the roller: the wire as it was before it (``base``), the angle θ₀ already
    there, the roller angle γ at first touch, the most it was wrapped to, and, once the roller
    backs off, the springback drawn for that."""

    position: float
    roll: float
    base: Wire
    before: float
    contact: float
    wrapped: float
    springback: float | None = None
    dragged: float = 0.0  # m the rollers pulled the wire through towards the bend


class TrueWire:
    """The wire of ``stock`` as it really is, springing back by hidden a and b drawn from ``rng``."""

    def __init__(self, stock: WireStock, rng: np.random.Generator):
        self.stock = stock
        self.bender = Bender(stock.diameter / 2)
        a, b = SPRINGBACK[stock.material]
        self.a, self.b = (value * rng.uniform(1 - SPREAD, 1 + SPREAD) for value in (a, b))
        self.rng = rng
        self.shape = Wire.straight(stock.length, SAMPLE_STEP)
        self.bends: list[TrueBend] = []
        self.press: _Press | None = None
        self._roller = -np.inf  # rad: the roller's angle at the last step
        self.plastic_moment = YIELD_STRESS[stock.material] * stock.diameter**3 / 6  # N·m
        self.load = 0.0  # N·m the wire bears on the roller now

    def grip_slip(self) -> float:
        """How far (m) the wire slides along itself as the fingers close on it: drawn from the seed."""
        return float(self.rng.uniform(-GRIP_SLIP, GRIP_SLIP))

    def springback(self, angle: float) -> float:
        """The hidden line's springback of a bend wrapped to ``angle`` (rad), without its noise."""
        return self.a * angle + self.b

    def roll(self, roller: float, machine_T_wire: pin.SE3, held_at: float) -> float:
        """The bending roller at ``roller`` rad, the wire lying at ``machine_T_wire`` with the
        hand holding it ``held_at`` m along. Returns how far (m) the rollers pulled the wire
        through towards the bend this step: the hand yields that much, or the wire slides in
        its fingers (the world decides which)."""
        rising, self._roller = roller > self._roller, roller
        if self.press is None and rising:
            self.press = self._touch(roller, machine_T_wire, held_at)
        press = self.press
        if press is None:
            self.load = 0.0
            return 0.0
        wrap = press.before + roller - press.contact
        if wrap >= press.wrapped:  # pressing on: the rollers wrap it further, and pull it through
            self.load = self.plastic_moment
            pulled = DRAG * (wrap - press.wrapped)
            press.wrapped, press.springback, press.dragged = wrap, None, press.dragged + pulled
            self.shape = press.base.bent(press.position - press.dragged, wrap, press.roll, self.bender.radius)
            return pulled
        if press.springback is None:  # backing off: the springback of the most it was wrapped
            drawn = self.springback(press.wrapped) + self.rng.normal(0.0, NOISE)
            press.springback = float(np.clip(drawn, 0.0, press.wrapped - press.before))
        rest = press.wrapped - press.springback
        self.load = self.plastic_moment * float(np.clip((wrap - rest) / max(press.springback, 1e-9), 0.0, 1.0))
        start = press.position - press.dragged  # the wire came through: the bend lies that much nearer the hand
        self.shape = press.base.bent(start, max(wrap, rest), press.roll, self.bender.radius)
        if wrap <= rest:  # the roller is off the wire: the bend is made
            self.bends = [b for b in self.bends if not self._same(b, press.position, press.roll)] + [
                TrueBend(start, press.roll, rest, press.wrapped, press.springback)
            ]
            self.press = None
        return 0.0

    def _touch(self, roller: float, machine_T_wire: pin.SE3, held_at: float) -> _Press | None:
        """A press, when the wire lies in the rollers and the roller at ``roller`` touches it."""
        shape = self.shape
        placed = transformed(shape.points, machine_T_wire)
        tangents = machine_T_wire.rotation @ shape.frames[:, :, 1].T  # 3 × n, machine frame
        line = np.hypot(placed[:, 0] - self.bender.radius, placed[:, 2] - WIRE_HEIGHT)
        crossing = np.flatnonzero((np.abs(placed[:, 1]) < SAMPLE_STEP) & (line < GROOVE) & (tangents[1] > 0.9))
        if len(crossing) == 0:
            return None
        k = crossing[np.argmin(np.abs(placed[crossing, 1]))]
        position = float(shape.s[k] - placed[k, 1] / tangents[1, k])  # where the wire crosses y = 0
        reach = -self.bender.die_centre[1]  # the wire lies in the rollers from the die on
        held = (shape.s >= position - reach) & (shape.s <= position)
        if not held_at < position - reach or np.any(line[held] > GROOVE) or np.any(placed[held, 1] > SAMPLE_STEP):
            return None
        contact = self.bender.start_angle(placed[shape.s > position])
        if contact is None or roller < contact:
            return None
        frame = machine_T_wire.rotation @ shape.pose_at(position)[1]
        normal = frame.T @ np.array([0.0, 0.0, 1.0])  # the machine's up in the wire's frame there
        roll = float(np.arctan2(normal[0], normal[2]))
        earlier = next((b for b in self.bends if self._same(b, position, roll)), None)
        before = earlier.angle if earlier is not None else 0.0
        if earlier is not None:
            position = earlier.position
        return _Press(position, roll, shape, before, contact, before)

    def _same(self, bend: TrueBend, position: float, roll: float) -> bool:
        """Whether a press crossing the rollers at ``position`` in plane ``roll`` presses ``bend``
        again: it lies on that bend's arc (the drag moved the arc nearer the hand than the plan
        put it, so the crossing need not be where the arc starts)."""
        turn = np.angle(np.exp(1j * (bend.roll - roll)))
        on_arc = bend.position - SAME_BEND < position < bend.position + bend.angle * self.bender.radius + SAME_BEND
        return on_arc and abs(turn) < SAME_PLANE
