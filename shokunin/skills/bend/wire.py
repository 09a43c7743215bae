"""A wire as a polyline with frames, and the bends that shape it (thesis §5.3).

A bend wraps the wire around the bending machine's centre roller: starting ``position`` m along
the wire, an arc of the roller's effective radius r = r_c + r_w (eq. 5.1e) through ``angle``
rad, in a plane ``twist`` rad about the wire from the previous bend's plane (eq. 5.1). A bent
wire's shape is its straight wire with the bends applied; where a newer arc overlaps an older one
it overrides it (the wire winds around the roller wherever it is pressed), and the wire beyond
the arc moves with it as a rigid body.

Frames: each sample carries the wire's material frame, columns x, y (the tangent, the wire's
axial direction) and z. A bend's plane is the material frame rolled about y by the bend's
*roll* (the sum of the twists up to it); the arc turns the tangent y about that plane's normal
z, towards -x. Rolls, unlike twists, do not depend on the other bends, so a set of bends gives
the same shape in any order, as long as their arcs do not overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Bend:
    """One bending action: where the arc starts along the wire (m), how far it turns (rad,
    0…π) and its plane's twist about the wire from the previous bend's plane (rad)."""

    position: float
    angle: float
    twist: float


@dataclass(frozen=True)
class BendingSet:
    """A wire of ``length`` m with ``bends`` in order along it, laid from ``start`` (a point)
    with ``frame`` (3 × 3, columns x, y: the first straight's direction, z: the first bend's
    plane normal): what the parameterization gives and the planners order."""

    bends: tuple[Bend, ...]
    length: float
    radius: float  # m: the effective bend radius r_c + r_w
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))

    def rolls(self) -> np.ndarray:
        """Each bend's plane about the wire from the start frame's z (rad): the twists summed."""
        return np.cumsum([bend.twist for bend in self.bends])

    def overlaps(self) -> list[int]:
        """Indices i whose arc runs into bend i + 1's (or past the wire's end, for the last)."""
        ends = [bend.position + bend.angle * self.radius for bend in self.bends]
        starts = [bend.position for bend in self.bends[1:]] + [self.length]
        return [i for i, (end, start) in enumerate(zip(ends, starts)) if end > start + 1e-12]

    def shape(self, step: float = 1e-4) -> Wire:
        """The bent wire, sampled every ``step`` m: laid straight by straight and arc by arc
        from the start, or, where arcs overlap (the newer overriding the older), bent bend by
        bend from the straight wire."""
        if self.ordered():
            return self.laid(step).wire
        wire = Wire.straight(self.length, step, self.start, self.frame)
        for bend, roll in zip(self.bends, self.rolls()):
            wire = wire.bent(bend.position, bend.angle, roll, self.radius)
        return wire

    def laid(self, step: float = 1e-4) -> Laid:
        """An ordered set's wire (see :meth:`ordered`) laid from the start, sampled every
        ``step`` m, with where each arc starts and its plane."""
        wire = Wire.straight(self.length, step, self.start, self.frame)
        s, points, frames = wire.s, wire.points.copy(), wire.frames.copy()
        point, frame, along, first = self.start.astype(float), self.frame.astype(float), 0.0, 0  # first: unlaid sample
        starts, planes = np.zeros((len(self.bends), 3)), np.zeros((len(self.bends), 3, 3))
        for i, (bend, roll) in enumerate(zip(self.bends, self.rolls())):
            arc_from = int(np.searchsorted(s, bend.position, side="right"))
            points[first:arc_from] = point + (s[first:arc_from] - along)[:, None] * frame[:, 1]
            frames[first:arc_from] = frame
            point = point + (bend.position - along) * frame[:, 1]
            plane = frame @ _roll(roll)
            starts[i], planes[i] = point, plane
            centre = point - self.radius * plane[:, 0]
            along = min(bend.position + bend.angle * self.radius, self.length)
            first = int(np.searchsorted(s, along, side="right"))
            turns = np.append(s[arc_from:first], along) - bend.position
            turns /= self.radius
            arc, arc_frames = _arc_points(centre, plane, self.radius, turns), _arc_frames(plane, turns, roll)
            points[arc_from:first], frames[arc_from:first] = arc[:-1], arc_frames[:-1]
            point, frame = arc[-1], arc_frames[-1]
        points[first:] = point + (s[first:] - along)[:, None] * frame[:, 1]
        frames[first:] = frame
        return Laid(self, Wire(s, points, frames), starts, planes)

    def ordered(self) -> bool:
        """Whether each arc ends before the next begins, the first on the wire: then the
        bends can be laid in one pass from the start (the last may run off the wire's end)."""
        on_wire = all(0.0 <= bend.position < self.length for bend in self.bends)
        return on_wire and all(i == len(self.bends) - 1 for i in self.overlaps())


@dataclass(frozen=True)
class Wire:
    """Samples along a wire: arc length ``s`` (m, increasing from 0), ``points`` (n × 3) and
    material ``frames`` (n × 3 × 3, columns x, y = tangent, z)."""

    s: np.ndarray
    points: np.ndarray
    frames: np.ndarray

    @classmethod
    def straight(
        cls, length: float, step: float = 1e-4, start: np.ndarray | None = None, frame: np.ndarray | None = None
    ) -> Wire:
        """A straight wire from ``start`` (default the origin) along ``frame``'s y (default the
        identity), sampled at most ``step`` m apart."""
        if length <= 0 or step <= 0:
            raise ValueError(f"a wire needs a positive length and step (got {length}, {step})")
        s = np.linspace(0.0, length, int(np.ceil(length / step - 1e-9)) + 1)
        start = np.zeros(3) if start is None else np.asarray(start, dtype=float)
        frame = np.eye(3) if frame is None else np.asarray(frame, dtype=float)
        return cls(s, start + s[:, None] * frame[:, 1], np.repeat(frame[None], len(s), axis=0))

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose_at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Point and material frame ``s`` m along the wire (exact on straights; on arcs, to the
        sample spacing)."""
        k = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2))
        frame = self.frames[k]
        return self.points[k] + (s - self.s[k]) * frame[:, 1], frame

    def bent(self, position: float, angle: float, roll: float, radius: float) -> Wire:
        """This wire with the stretch from ``position`` wound around a roller of ``radius`` by
        ``angle`` in the plane rolled ``roll`` about the wire (what was there before is
        overridden); the rest of the wire, beyond the arc, moves with its end."""
        plane, centre, (end,), (new_point,), (old_point,), (rotation,) = self._winding(position, [angle], roll, radius)
        inside = (self.s > position) & (self.s <= end)
        beyond = self.s > end
        points, frames = self.points.copy(), self.frames.copy()
        turns = (self.s[inside] - position) / radius
        points[inside] = _arc_points(centre, plane, radius, turns)
        frames[inside] = _arc_frames(plane, turns, roll)
        if beyond.any():
            points[beyond] = new_point + (points[beyond] - old_point) @ rotation.T
            frames[beyond] = rotation @ frames[beyond]
        return Wire(self.s, points, frames)

    def bent_sweep(self, position: float, angles: np.ndarray, roll: float, radius: float) -> np.ndarray:
        """The points of :meth:`bent` at each of ``angles`` (k × n × 3), all at once: a bend's
        collision sweep. The arc's points are the same at every angle (only how far it reaches
        differs); the wire beyond it turns with its end."""
        plane, centre, ends, new_points, old_points, rotations = self._winding(position, angles, roll, radius)
        along = (self.s - position) / radius
        arc = _arc_points(centre, plane, radius, along)
        moved = new_points[:, None] + np.einsum("knj,kij->kni", self.points[None] - old_points[:, None], rotations)
        inside = (self.s > position) & (self.s[None] <= ends[:, None])
        beyond = self.s[None] > ends[:, None]
        return np.where(inside[..., None], arc[None], np.where(beyond[..., None], moved, self.points[None]))

    def _winding(self, position: float, angles, roll: float, radius: float) -> tuple:
        """What bending at ``position`` by each of ``angles`` needs: the bend's plane (x towards
        the side opposite the roller, y along, z its normal) and the roller's centre; for each
        angle, where the arc ends along the wire, the arc's end point, the wire's point there
        before, and the rotation taking the wire beyond with it (the nearest rotation: rounding
        errors do not compound from bend to bend)."""
        if not 0.0 <= position < self.length:
            raise ValueError(f"a bend at {position * 1e3:.1f} mm lies off the wire (0 to {self.length * 1e3:.1f} mm)")
        angles = np.asarray(angles, dtype=float)
        wrong = angles[(angles < 0.0) | (angles > np.pi + 1e-9)]
        if len(wrong):
            raise ValueError(f"a bend angle must lie in [0, π] rad, got {wrong[0]:.3f}")
        ends = np.minimum(position + angles * radius, self.length)
        p0, frame0 = self.pose_at(position)
        plane = frame0 @ _roll(roll)
        centre = p0 - radius * plane[:, 0]
        turns = (ends - position) / radius
        before = [self.pose_at(end) for end in ends]
        old_points = np.array([point for point, _ in before])
        old_frames = np.array([frame for _, frame in before])
        new_frames = _arc_frames(plane, turns, roll)
        new_points = _arc_points(centre, plane, radius, turns)
        u, _, vt = np.linalg.svd(new_frames @ old_frames.transpose(0, 2, 1))
        return plane, centre, ends, new_points, old_points, u @ vt


@dataclass(frozen=True)
class Laid:
    """An ordered bending set laid out (:meth:`BendingSet.laid`): its wire and, bend by bend,
    where the arc starts and its plane (columns x away from the roller, y along, z the axis)."""

    bending: BendingSet
    wire: Wire
    starts: np.ndarray  # m × 3
    planes: np.ndarray  # m × 3 × 3

    def pullback(self, forces: np.ndarray) -> tuple[np.ndarray, ...]:
        """How Σ_k forces_k · p_k over the wire's samples p_k changes with each bend's
        position, angle and twist (per m, rad, rad), and with a shift of the start (the sum of
        the forces) and a small rotation about it (their moment about the start, world axes):
        the analytic gradient of anything that pulls on the samples. Each parameter moves the
        wire beyond its bend rigidly, sampled at the same arc lengths: a twist turns it about the
        tangent at the arc's start; a larger angle turns it about the roller's axis while it
        slides back r per rad along itself; a later position carries it along the arc's
        first tangent while it slides back as far. The next bend stays where it is along the
        wire, so beyond it the slide is undone."""
        s, points, tangents = self.wire.s, self.wire.points, self.wire.frames[:, :, 1]
        forces = np.asarray(forces, dtype=float)

        def beyond(values: np.ndarray) -> np.ndarray:  # row k: the sum of values over samples k, k + 1, ...
            return np.concatenate([np.cumsum(values[::-1], axis=0)[::-1], np.zeros((1, *values.shape[1:]))])

        force, moment = beyond(forces), beyond(np.cross(points, forces))
        along = beyond(np.einsum("ij,ij->i", tangents, forces))
        bends = self.bending.bends
        radius = self.bending.radius
        positions = np.array([bend.position for bend in bends])
        from_start = np.searchsorted(s, positions, side="right")
        from_end = np.searchsorted(s, positions + np.array([bend.angle for bend in bends]) * radius, side="right")
        axes, centres = self.planes[:, :, 2], self.starts - radius * self.planes[:, :, 0]
        firsts = self.planes[:, :, 1]  # each arc's first tangent
        d_twist = np.einsum("ij,ij->i", firsts, moment[from_start] - np.cross(self.starts, force[from_start]))
        slide = np.einsum("ij,ij->i", firsts, force[from_start]) - along[from_start]
        slide_next = np.append(slide[1:], 0.0)
        turn = np.einsum("ij,ij->i", axes, moment[from_end] - np.cross(centres, force[from_end]))
        d_angle = turn - radius * (along[from_end] + slide_next)
        d_position = slide - slide_next
        start = self.bending.start
        return d_position, d_angle, d_twist, force[0], moment[0] - np.cross(start, force[0])


def _arc_points(centre: np.ndarray, plane: np.ndarray, radius: float, turns: np.ndarray) -> np.ndarray:
    """Points ``turns`` rad round a roller of ``radius`` about ``centre``, in the bend's ``plane``
    (x away from the roller at the arc's start, y along the wire there)."""
    return centre + radius * (np.cos(turns)[:, None] * plane[:, 0] + np.sin(turns)[:, None] * plane[:, 1])


def _arc_frames(plane: np.ndarray, turns: np.ndarray, roll: float) -> np.ndarray:
    """The wire's material frames there: the plane turned about its normal, rolled back."""
    return plane @ _about_z(turns) @ _roll(-roll)


def _roll(angle: float) -> np.ndarray:
    """Rotation about y (the wire) by ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _about_z(angles: np.ndarray) -> np.ndarray:
    """Rotations about z by each of ``angles`` (k × 3 × 3): turning y towards -x."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(angles), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out
