"""The bending machine (thesis §5.3.1, Fig. 5.3; sizes from docs/reference.md) and whether it can
make a bend on a wire as it is.

Machine frame: the centre roller's axis is the z axis, its top plate z = 0, rollers standing
``PILLAR_HEIGHT`` on it. The wire lies at ``WIRE_HEIGHT`` along +y, touching the centre roller's
+x side; the robot holds the part before the bend (y < 0), pressed against the die roller on its
+x side; the bending roller orbits the centre roller at ``ORBIT`` and, turning counter-clockwise
from where it first touches the wire (the start angle γ), wraps the part beyond the bend (y > 0)
around the centre roller: to γ + θ for a bend of θ (the end angle). It turns both ways from its
homed zero (+x) until it would hit the die. A bend the other way round is the same bend with the
wire rolled half a turn about itself, which the robot does.

A bend is checked on the wire's shape at that point of the sequence, swept from 0 to θ: the wire
must reach the die and the bending roller, and no part of it may run into a roller, the
machine's body or the table. Each failure says which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin.skills.bend.wire import Wire
from shokunin.skills.geometry.transforms import rotated

CENTRE_RADIUS = 0.00775  # m: centre and bending rollers
BENDING_RADIUS = 0.00775
DIE_RADIUS = 0.0075
ORBIT = 0.0245  # m: centre to centre, centre roller to bending roller and to the die
PILLAR_HEIGHT = 0.035  # m: the rollers stand this high on the top plate
WIRE_HEIGHT = 0.02  # m: the wire's axis above the top plate, between the rollers
BODY_HALF = 0.06  # m: the machine's body below the plate, 120 × 120 mm
BODY_HEIGHT = 0.1  # m: the plate stands this high above the table
SWEEP_STEP = np.radians(10.0)  # rad: a bend is checked every this much of its turn
CLEARANCE = 2e-4  # m: wire within a roller by less than this is touching it, not colliding
OBSTACLES = frozenset({"table", "body", "centre roller", "die", "bending roller"})  # what the wire may not run into


@dataclass(frozen=True)
class BendCheck:
    """Whether the machine can make a bend, its roller's start and end angles (rad, from the
    homed zero) and, if not, why."""

    feasible: bool
    reason: str = ""
    start_angle: float = np.nan
    end_angle: float = np.nan


@dataclass(frozen=True)
class Bender:
    """The machine for a wire of ``wire_radius`` m (2.9 mm sleeved steel by default), checking
    the wire against ``obstacles`` (the names :meth:`collision` gives) with ``clearance``."""

    wire_radius: float = 0.00145
    obstacles: frozenset[str] = OBSTACLES
    clearance: float = CLEARANCE

    @property
    def radius(self) -> float:
        """The effective bend radius r_c + r_w (eq. 5.1e)."""
        return CENTRE_RADIUS + self.wire_radius

    @property
    def die_centre(self) -> np.ndarray:
        x = CENTRE_RADIUS + 2 * self.wire_radius + DIE_RADIUS
        return np.array([x, -np.sqrt(ORBIT**2 - x**2)])

    def rollers(self, roller: float) -> dict[str, tuple[np.ndarray, float]]:
        """Each roller's centre (machine x, y) and radius, the bending roller at ``roller`` rad
        from its homed zero; they stand PILLAR_HEIGHT on the top plate."""
        return {
            "centre roller": (np.zeros(2), CENTRE_RADIUS),
            "die": (self.die_centre, DIE_RADIUS),
            "bending roller": (ORBIT * np.array([np.cos(roller), np.sin(roller)]), BENDING_RADIUS),
        }

    def roller_range(self) -> tuple[float, float]:
        """The bending roller's angles (rad) either side of its homed zero, up to the die."""
        die = np.arctan2(self.die_centre[1], self.die_centre[0])
        clear = 2 * np.arcsin((BENDING_RADIUS + DIE_RADIUS) / (2 * ORBIT))
        return die + clear, die + 2 * np.pi - clear

    def straight_start_angle(self) -> float:
        """γ for a straight wire: the bending roller just touches it (Fig. 5.3(b))."""
        return float(np.arccos((CENTRE_RADIUS + 2 * self.wire_radius + BENDING_RADIUS) / ORBIT))

    def placement(self, wire: Wire, position: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
        """The rotation and translation taking the wire's frame to the machine's when the wire
        lies in the machine to be bent at ``position`` in the plane rolled ``roll`` about it (the
        bend's plane horizontal)."""
        point, frame = wire.pose_at(position)
        c, s = np.cos(roll), np.sin(roll)
        plane = frame @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return plane.T, np.array([self.radius, 0.0, WIRE_HEIGHT]) - plane.T @ point

    def placed(self, wire: Wire, position: float, roll: float) -> np.ndarray:
        """The wire's points in the machine frame when it lies there for that bend."""
        rotation, translation = self.placement(wire, position, roll)
        return rotated(wire.points, rotation) + translation

    def check(self, wire: Wire, position: float, angle: float, roll: float) -> BendCheck:
        """Can the machine bend ``wire`` (its shape now) at ``position`` by ``angle`` in the
        plane rolled ``roll``? Checked from the start to the end of the bend."""
        placed = self.placed(wire, position, roll)
        before = placed[wire.s < position]
        if len(before) == 0 or -before[:, 1].min() < -self.die_centre[1]:
            return BendCheck(False, f"the wire before the bend ({position * 1e3:.1f} mm) is too short to reach the die")
        start = self.start_angle(placed[wire.s > position])
        if start is None:
            return BendCheck(False, f"the wire beyond {position * 1e3:.1f} mm does not reach the bending roller")
        end = start + angle
        high = self.roller_range()[1]
        if end > high:
            return BendCheck(
                False, f"the bend needs the roller at {np.degrees(end):.0f}°, past its range ({np.degrees(high):.0f}°)"
            )
        rotation, translation = self.placement(wire, position, roll)  # bending moves nothing before the bend
        turns = np.linspace(0.0, angle, max(2, int(np.ceil(angle / SWEEP_STEP)) + 1))
        shapes = wire.bent_sweep(position, turns, roll, self.radius) @ rotation.T + translation
        for turn, shape in zip(turns, shapes, strict=True):
            problem = self.collision(shape, wire.s, position, float(turn), start + float(turn))
            if problem:
                return BendCheck(
                    False, f"at {np.degrees(turn):.0f}° of {np.degrees(angle):.0f}°: {problem}", start, end
                )
        return BendCheck(True, "", start, end)

    def start_angle(self, beyond: np.ndarray) -> float | None:
        """The smallest roller angle from zero at which the bending roller touches the wire's
        points ``beyond`` the bend (machine frame), or None if it never does within its range."""
        within = beyond[(beyond[:, 2] > -self.wire_radius) & (beyond[:, 2] < PILLAR_HEIGHT + self.wire_radius)]
        if len(within) == 0:
            return None
        reach = BENDING_RADIUS + self.wire_radius
        distance = np.linalg.norm(within[:, :2], axis=1)
        cosine = (distance**2 + ORBIT**2 - reach**2) / (2 * ORBIT * np.maximum(distance, 1e-12))
        touching = np.abs(cosine) <= 1.0
        if not touching.any():
            return None
        heading = np.arctan2(within[touching, 1], within[touching, 0])
        first = np.mod(
            heading - np.arccos(cosine[touching]), 2 * np.pi
        )  # where the roller's circle first meets the point, turning up from zero
        first[first > np.pi * 1.5] -= 2 * np.pi
        first = first[(first >= 0.0) & (first <= self.roller_range()[1])]
        return float(first.min()) if len(first) else None

    def collision(self, points: np.ndarray, s: np.ndarray, position: float, turn: float, roller: float) -> str:
        """What the placed wire runs into, with the bending roller at ``roller`` rad, or ""."""
        r_w = self.wire_radius
        if "table" in self.obstacles and np.any(points[:, 2] < -BODY_HEIGHT + r_w):
            return "the wire hits the table"
        over_body = np.all(np.abs(points[:, :2]) < BODY_HALF, axis=1)
        if "body" in self.obstacles and np.any(over_body & (points[:, 2] < r_w)):
            return "the wire hits the machine's body"
        band = (points[:, 2] > -r_w) & (points[:, 2] < PILLAR_HEIGHT + r_w)
        for name, (centre, radius) in self.rollers(roller).items():
            if name not in self.obstacles:
                continue
            inside = band & (np.linalg.norm(points[:, :2] - centre, axis=1) < radius + r_w - self.clearance)
            if inside.any():
                where = s[inside][0]
                return f"the wire {where * 1e3:.1f} mm along it runs into the {name}"
        return ""
