"""Coarse-to-fine bending parameterization (thesis §5.3.2, Algorithm 4, eqs. 5.1–5.4).

A goal curve, given as dense points, becomes a :class:`~shokunin.skills.bend.wire.BendingSet` the
bending machine can make. Coarse: pivot points are added one at a time where the goal lies
farthest from the polyline through them (Douglas–Peucker's rule); each interior pivot becomes an
arc of the roller's radius r = r_c + r_w tangent to its two segments (arc adaption, eq. 5.1);
arcs that run into each other are merged into one that keeps the wire's direction (eqs.
5.2–5.3). Because the roller's radius caps the curvature, more pivots do not always fit better:
pivots are added while the error falls, until it is below ε (the incremental stop rule). Fine:
SLSQP moves each bend's angle, twist and position within bounds of its coarse value, keeping the
order and no overlap (eq. 5.4), to lower the mean distance from the goal to the wire plus a smooth
maximum of it (eq. 5.4a's mean alone lets the wire's free end drift: on Table 5.2's curves the
largest error, nearly always at the far end, stayed at 0.97 mm against the thesis's 0.78).

The uniform-sampling baseline of Table 5.2 takes the same number of pivots evenly along the goal.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import approx_fprime, minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from shokunin.skills.bend.curve import describe, sharp_corners
from shokunin.skills.bend.wire import Bend, BendingSet

ERROR_STEP = 1e-4  # m: the goal and the wire resampled this finely to measure the error (thesis: 0.1 mm)
FIT_STEP = 5e-4  # m: ... and this finely inside the optimiser, where the error is point to polyline
ANGLE_BOUND = np.radians(20.0)  # rad: how far the refinement may move a bend's angle or twist (docs/reference.md)
POSITION_BOUND = 0.02  # m: ... and its position along the wire
SHIFT_BOUND = 0.002  # m: how far the refinement may move the wire's start
SMOOTH_MAX_POWER = 8  # the power mean of the distances that stands for their maximum in the objective
MAX_ITERATIONS = 100
F_TOLERANCE = 1e-4  # of the objective in mm
MIN_BEND = np.radians(0.5)  # rad: a pivot turning less than this is no bend (finer than the machine's 2° step)
MAX_TURN = np.radians(170.0)  # rad: turning more than this at a pivot, the arc's tangents run off to infinity


@dataclass(frozen=True)
class Fit:
    """A parameterization and how well it represents the goal."""

    bending: BendingSet
    pivots: int  # n: interior pivot points of the coarse polyline
    mean_error: float  # m: mean distance from the goal's points to the wire
    max_error: float  # m
    rmse: float  # m: root mean square of those distances (what the bend tree's final check measures)


def resample(points: np.ndarray, step: float) -> np.ndarray:
    """The polyline through ``points`` resampled every ``step`` m of its length (ends kept)."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2 or not np.isfinite(points).all():
        raise ValueError(f"a goal curve is k × 3 finite points, k ≥ 2; got shape {points.shape}")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    if s[-1] <= 0:
        raise ValueError("a goal curve must have a length")
    at = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    return np.column_stack([np.interp(at, s, points[:, i]) for i in range(3)])


def errors(goal: np.ndarray, bending: BendingSet, step: float = ERROR_STEP) -> np.ndarray:
    """Distance (m) from each of the goal's points to the bent wire (sampled every ``step``)."""
    return cKDTree(bending.shape(step).points).query(goal)[0]


def arcs_through(pivots: np.ndarray, radius: float, length: float | None = None) -> BendingSet:
    """Arc adaption (eq. 5.1): a bend at each interior pivot, tangent to both of its segments,
    arcs that overlap merged (eqs. 5.2–5.3) into one turning from the first's incoming direction
    to the last's outgoing one. The wire is ``length`` m long (the goal's length: the wire cut
    for it), or as long as the filleted polyline."""
    directions = np.diff(pivots, axis=0)
    lengths = np.linalg.norm(directions, axis=1)
    directions = directions / lengths[:, None]
    corners = []  # [incoming, outgoing, position of the arc's start along the wire]
    along = lengths[0]  # the wire's length up to the next pivot, cut by the previous arc
    for i in range(1, len(pivots) - 1):
        incoming, outgoing = directions[i - 1], directions[i]
        angle = _angle(incoming, outgoing)
        tangent = radius * np.tan(angle / 2)
        position = max(along - tangent, 0.0)  # a first arc longer than its straight starts the wire
        corners.append([incoming, outgoing, position])
        along = position + angle * radius + lengths[i] - tangent
    total = length if length is not None else along
    merged: list[list] = []
    for corner in corners:
        merged.append(corner)
        while len(merged) > 1 and _arc_end(merged[-2], radius) > merged[-1][2]:  # eq. 5.2: δl > 0
            last = merged.pop()
            merged[-1] = [merged[-1][0], last[1], merged[-1][2]]  # eq. 5.3: one arc from the first's start
    if merged and _arc_end(merged[-1], radius) > total:
        total = _arc_end(merged[-1], radius)  # the last arc needs the wire it winds
    return _bending(merged, total, radius, pivots[0], directions[0])


def coarse(goal: np.ndarray, radius: float, tolerance: float, uniform: int | None = None, start: float = 0.0) -> Fit:
    """Algorithm 4's coarse stage on ``goal`` (dense points, m): pivots added at the farthest
    point (or, with ``uniform``, that many interior pivots evenly along the goal), each time
    adapting and merging arcs, while the mean error falls and exceeds ``tolerance``. With
    ``start`` (m) the loop begins from the Douglas–Peucker polyline within that distance of the
    goal instead of from its two ends (the thesis's code: 1 mm, 0.2 mm for helices and spirals,
    whose first few pivots fit worse and worse and would stop the loop at once)."""
    goal = resample(goal, ERROR_STEP)
    length = float(np.linalg.norm(np.diff(goal, axis=0), axis=1).sum())
    if uniform is not None:
        return _fit(goal, np.unique(np.round(np.linspace(0, len(goal) - 1, uniform + 2)).astype(int)), radius, length)
    pivots = [0, len(goal) - 1]
    while start > 0 and (_reverses(goal[pivots]) or _farthest(goal, pivots)[1] > start):
        pivots = sorted({*pivots, _farthest(goal, pivots)[0]})
    best: Fit | None = None
    while best is None or best.mean_error > tolerance:
        candidate = sorted({*pivots, _farthest(goal, pivots)[0]})
        while _reverses(goal[candidate]) and len(candidate) < len(goal):  # a closed goal's first pivots
            candidate = sorted({*candidate, _farthest(goal, candidate)[0]})
        if len(candidate) == len(pivots):
            break  # the polyline passes through every point
        fit = _fit(goal, candidate, radius, length)
        if best is not None and fit.mean_error > best.mean_error:
            break  # line 12: more pivots fit worse, the roller's radius caps the curvature
        pivots, best = candidate, fit
    return best if best is not None else _fit(goal, pivots, radius, length)  # None: a goal of two points


def _fit(goal: np.ndarray, pivots, radius: float, length: float) -> Fit:
    """The arcs through the goal's points at indices ``pivots`` (the ends included), and their error."""
    bending = arcs_through(goal[pivots], radius, length)
    found = errors(goal, bending)
    return Fit(bending, len(pivots) - 2, float(found.mean()), float(found.max()), _rms(found))


def refine(goal: np.ndarray, fit: Fit, exact_gradient: bool = True) -> Fit:
    """The optimal refinement (eq. 5.4): SLSQP over every bend's angle, twist and position,
    each within ``ANGLE_BOUND`` / ``POSITION_BOUND`` of its coarse value (angles in [0, π],
    positions on the wire), the order kept and no two arcs overlapping (l_i + θ_i r ≤ l_i+1),
    minimising the mean distance from the goal to the wire plus its ``SMOOTH_MAX_POWER`` power
    mean (a maximum with a gradient). The wire's first straight may turn and its start move
    too (a rotation vector within ``ANGLE_BOUND``, a shift within ``SHIFT_BOUND``): the coarse
    stage lays it from the goal's first point towards the first pivot, which lies on the goal's
    first bend rather than where its tangents meet, and a wire is laid where its shape fits
    best. Positions are in mm inside the optimiser, so that its variables and objective have
    like scales. The objective's gradient is exact (the wire's pullback); ``exact_gradient``
    False takes SciPy's finite differences instead, 3m + 7 objectives a step (the benchmark's
    peer)."""
    bending = fit.bending
    m = len(bending.bends)
    if m == 0:
        return fit
    fine_goal = resample(goal, FIT_STEP)
    coarse_x = np.array(
        [[b.angle for b in bending.bends], [b.twist for b in bending.bends], [b.position * 1e3 for b in bending.bends]]
    ).ravel()
    bounds = [(max(0.0, a - ANGLE_BOUND), min(np.pi, a + ANGLE_BOUND)) for a in coarse_x[:m]]
    bounds += [(t - ANGLE_BOUND, t + ANGLE_BOUND) for t in coarse_x[m : 2 * m]]
    bounds += [
        (max(0.0, p - POSITION_BOUND * 1e3), min(bending.length * 1e3, p + POSITION_BOUND * 1e3))
        for p in coarse_x[2 * m :]
    ]
    bounds += [(-ANGLE_BOUND, ANGLE_BOUND)] * 3 + [(-SHIFT_BOUND * 1e3, SHIFT_BOUND * 1e3)] * 3
    coarse_x = np.append(coarse_x, np.zeros(6))
    radius_mm = bending.radius * 1e3

    def unpack(x: np.ndarray) -> BendingSet:
        bends = tuple(Bend(p * 1e-3, a, t) for a, t, p in zip(x[:m], x[m : 2 * m], x[2 * m : 3 * m]))
        return BendingSet(
            bends,
            bending.length,
            bending.radius,
            bending.start + x[3 * m + 3 :] * 1e-3,
            Rotation.from_rotvec(x[3 * m : 3 * m + 3]).as_matrix() @ bending.frame,
        )

    def objective_mm(x: np.ndarray) -> float:
        return _objective_mm(fine_goal, unpack(x))

    def objective_and_gradient(x: np.ndarray) -> tuple[float, np.ndarray]:
        """The objective and its gradient: analytic for arcs in order (:meth:`Laid.pullback`),
        else (SLSQP may step where arcs overlap) by finite differences."""
        candidate = unpack(x)
        if not candidate.ordered():
            return objective_mm(x), approx_fprime(x, objective_mm, 1e-6)
        laid = candidate.laid(FIT_STEP)
        distances, (a, b, t), closest = _polyline_nearest(fine_goal, laid.wire.points)
        value, slope = _mean_and_smooth_max(distances * 1e3)
        away = (fine_goal - closest) / np.maximum(distances, 1e-12)[:, None]
        pull = -1e3 * slope[:, None] * away  # ∂value/∂(the closest point), per m
        forces = np.zeros_like(laid.wire.points)
        np.add.at(forces, a, (1 - t)[:, None] * pull)
        np.add.at(forces, b, t[:, None] * pull)
        d_position, d_angle, d_twist, force, moment = laid.pullback(forces)
        rotvec = x[3 * m : 3 * m + 3]
        turned = pin.exp3(rotvec) @ pin.Jexp3(rotvec)  # the rotation vector's left Jacobian
        return value, np.concatenate([d_angle, d_twist, d_position * 1e-3, turned.T @ moment, force * 1e-3])

    def gaps(x: np.ndarray) -> np.ndarray:  # eq. 5.4d, ≥ 0: each arc ends before the next starts, the last on the wire
        starts = np.append(x[2 * m + 1 : 3 * m], bending.length * 1e3)
        return starts - (x[2 * m : 3 * m] + x[:m] * radius_mm)

    gaps_jacobian = np.zeros((m, len(coarse_x)))  # the gaps are linear in x
    gaps_jacobian[np.arange(m), np.arange(m)] = -radius_mm
    gaps_jacobian[np.arange(m), 2 * m + np.arange(m)] = -1.0
    gaps_jacobian[np.arange(m - 1), 2 * m + 1 + np.arange(m - 1)] = 1.0
    start = np.clip(coarse_x, [b[0] for b in bounds], [b[1] for b in bounds])
    result = minimize(
        objective_and_gradient if exact_gradient else objective_mm,
        start,
        jac=exact_gradient,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": gaps, "jac": lambda _: gaps_jacobian}],
        options={"maxiter": MAX_ITERATIONS, "ftol": F_TOLERANCE, "eps": 1e-6},
    )
    x = result.x if np.all(gaps(result.x) >= -1e-6) and objective_mm(result.x) < objective_mm(start) else start
    refined = unpack(x)
    found = errors(resample(goal, ERROR_STEP), refined)
    return Fit(refined, fit.pivots, float(found.mean()), float(found.max()), _rms(found))


def parameterize(goal: np.ndarray, radius: float, tolerance: float = 5e-4, start: float = 0.0) -> tuple[Fit, Fit]:
    """Algorithm 4: the coarse fit (``start``: see :func:`coarse`) and its refinement."""
    rough = coarse(goal, radius, tolerance, start=start)
    return rough, refine(goal, rough)


def misfit(goal: np.ndarray, fit: Fit, limit: float) -> str:
    """Why ``fit`` cannot stand for ``goal`` (points, m), or "" when it can: its RMSE from the
    goal is over ``limit`` (m). Names the stretch of the goal (mm along it, and its points) that
    the wire misses by more than ``limit`` about where it misses most, and the goal's corners
    there sharper than the roller (:func:`~shokunin.skills.bend.curve.sharp_corners`), which
    it can only round off; so that a curve the machine cannot make is refused saying where."""
    if fit.rmse <= limit:
        return ""
    goal = np.asarray(goal, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(goal, axis=0), axis=1))])  # the goal's points along it
    dense = resample(goal, ERROR_STEP)
    along = np.linspace(0.0, s[-1], len(dense))  # as resample lays them
    found = errors(dense, fit.bending)
    worst = int(np.argmax(found))
    near = np.flatnonzero(found <= limit)
    first = int(near[near < worst].max(initial=-1)) + 1
    last = int(near[near > worst].min(initial=len(dense))) - 1

    def at(k: int) -> str:  # mm along the goal, and the goal's point there
        return f"{along[k] * 1e3:.1f} mm (point {int(np.abs(s - along[k]).argmin())})"

    radius = fit.bending.radius
    corners = [
        c for c in sharp_corners(goal, radius) if along[first] - radius <= c.at <= along[last] + radius
    ]  # the wire leaves the goal up to a tangent's length before a corner
    bends = len(fit.bending.bends)
    text = (
        f"fitted with {bends} bend{'s' * (bends != 1)}, the wire lies {fit.rmse * 1e3:.2f} mm RMSE from the goal "
        f"(mean {fit.mean_error * 1e3:.2f} mm), more than {limit * 1e3:g} mm; it misses the goal by more than "
        f"{limit * 1e3:g} mm from {at(first)} to {at(last)} along it, by {found[worst] * 1e3:.1f} mm at {at(worst)}"
    )
    if corners:
        return text + (
            f": there the goal turns sharper than the roller's {radius * 1e3:.1f} mm radius allows, "
            f"at {describe(corners)}"
        )
    return text + (
        f": the goal turns no tighter than the roller's {radius * 1e3:.1f} mm radius there, "
        f"but Algorithm 4 found no better fit ({fit.pivots} pivots)"
    )


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def _reverses(pivots: np.ndarray) -> bool:
    """Whether the polyline turns back on itself (by more than ``MAX_TURN``) at a pivot."""
    directions = np.diff(pivots, axis=0)
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    return bool(np.any(np.einsum("ij,ij->i", directions[:-1], directions[1:]) < np.cos(MAX_TURN)))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def _arc_end(corner: list, radius: float) -> float:
    return corner[2] + _angle(corner[0], corner[1]) * radius


def _bending(corners: list, length: float, radius: float, start: np.ndarray, first: np.ndarray) -> BendingSet:
    """The bending set of arcs given as [incoming, outgoing, position] corners: angles between
    the directions, twists between successive planes (signed about the wire; eq. 5.1b), laid
    from ``start`` along ``first``."""
    normals = []
    for incoming, outgoing, _ in corners:
        normal = np.cross(incoming, outgoing)
        normals.append(normal / np.linalg.norm(normal) if np.linalg.norm(normal) > 1e-9 else None)
    known = next((n for n in normals if n is not None), _any_normal(first))
    filled = []
    for normal in normals:  # a straight "corner" keeps the plane before it
        known = normal if normal is not None else known
        filled.append(known)
    frame = np.column_stack([np.cross(first, filled[0] if filled else known), first, filled[0] if filled else known])
    bends, previous = [], frame[:, 2]
    for (incoming, outgoing, position), normal in zip(corners, filled):
        if _angle(incoming, outgoing) < MIN_BEND:
            continue  # collinear pivots: nothing to bend
        bends.append(Bend(float(position), _angle(incoming, outgoing), _signed_angle(previous, normal, incoming)))
        previous = normal
    return BendingSet(tuple(bends), float(length), radius, np.asarray(start, dtype=float), frame)


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """The angle from ``a`` to ``b`` about ``axis`` (both projected across it)."""
    a = a - (a @ axis) * axis
    b = b - (b @ axis) * axis
    return float(np.arctan2(np.cross(a, b) @ axis, a @ b))


def _any_normal(direction: np.ndarray) -> np.ndarray:
    normal = np.cross(direction, [0.0, 0.0, 1.0] if abs(direction[2]) < 0.9 else [1.0, 0.0, 0.0])
    return normal / np.linalg.norm(normal)


def _farthest(goal: np.ndarray, pivots: list[int]) -> tuple[int, float]:
    """The goal point farthest from the polyline through the pivots (each point against the
    segment between the pivots around it, as Douglas–Peucker measures), and how far (m)."""
    best, where = -1.0, pivots[0]
    for a, b in itertools.pairwise(pivots):
        if b - a < 2:
            continue
        inner = goal[a + 1 : b]
        distance = _segment_distances(inner, goal[a], goal[b])
        k = int(np.argmax(distance))
        if distance[k] > best:
            best, where = float(distance[k]), a + 1 + k
    return where, max(best, 0.0)


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / max(ab @ ab, 1e-18), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _objective_mm(goal: np.ndarray, bending: BendingSet) -> float:
    """The refinement's objective (mm): the mean distance from the goal's points to the wire
    plus their ``SMOOTH_MAX_POWER`` power mean."""
    return _mean_and_smooth_max(1e3 * _polyline_nearest(goal, bending.shape(FIT_STEP).points)[0])[0]


def _mean_and_smooth_max(distances: np.ndarray) -> tuple[float, np.ndarray]:
    """The mean of ``distances`` plus their ``SMOOTH_MAX_POWER`` power mean, and its derivative
    by each distance."""
    power_mean = np.mean(distances**SMOOTH_MAX_POWER)
    value = float(distances.mean() + power_mean ** (1 / SMOOTH_MAX_POWER))
    slope = (1 + power_mean ** (1 / SMOOTH_MAX_POWER - 1) * distances ** (SMOOTH_MAX_POWER - 1)) / len(distances)
    return value, slope


def _polyline_nearest(points: np.ndarray, polyline: np.ndarray) -> tuple[np.ndarray, tuple, np.ndarray]:
    """Distance from each point to a densely sampled polyline, the nearest point's segment
    (vertex indices a, b and the fraction t from a to b) and the nearest point: on the segments
    either side of its nearest vertex (exact for a polyline whose segments are shorter than the
    distances)."""
    nearest = cKDTree(polyline).query(points)[1]
    before, after = np.maximum(nearest - 1, 0), np.minimum(nearest + 1, len(polyline) - 1)
    found = []
    for a, b in ((before, nearest), (nearest, after)):
        ab = polyline[b] - polyline[a]
        t = np.clip(
            np.einsum("ij,ij->i", points - polyline[a], ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1
        )
        closest = polyline[a] + t[:, None] * ab
        found.append((np.linalg.norm(points - closest, axis=1), a, b, t, closest))
    (d0, *first), (d1, *second) = found
    pick = d1 < d0
    a, b, t, closest = (np.where(pick[:, None] if x.ndim == 2 else pick, y, x) for x, y in zip(first, second))
    return np.minimum(d0, d1), (a, b, t), closest
