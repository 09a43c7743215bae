"""Point contact against primitive surfaces: signed distance, normal, and a spring–friction force.

The simulated F/T sensor pushes a held pen's tip against the *true* surface with this model:
normal force from penetration (stiffness, N/m), Coulomb friction opposing the tip's sliding. Shapes
are the scene's primitives, in their own frame: ``box`` (full sizes x, y, z; edges rounded by
``BOX_EDGE_RADIUS``), ``cylinder`` (radius,
length along z, centred), ``sphere`` (radius) and ``sphere_cap`` (sphere radius, height; base disk
at z = 0).
"""

from __future__ import annotations

import numpy as np

# m: a box's edges are broken (rounded), as a machined or folded box's are, so a tip pressed on
# one is pushed back along its bisector, not by a face it is not on.
BOX_EDGE_RADIUS = 0.001


def signed_distance(kind: str, size: dict, point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance (m; negative inside) from ``point`` (shape frame) to the surface, and the outward
    normal of the nearest surface point."""
    p = np.asarray(point, dtype=float)
    if kind == "box":
        half = np.array([size["x"], size["y"], size["z"]]) / 2
        distance, normal = _box(p, half - BOX_EDGE_RADIUS)  # the box's faces where they are, its edges rounded
        return distance - BOX_EDGE_RADIUS, normal
    if kind == "sphere":
        return _sphere(p, np.zeros(3), size["radius"])
    if kind == "cylinder":
        return _cylinder(p, size["radius"], size["length"] / 2)
    if kind == "sphere_cap":
        return _cap(p, size["radius"], size["height"])
    raise ValueError(f"no contact model for {kind!r} surfaces (box, cylinder, sphere, sphere_cap)")


def _box(p: np.ndarray, half: np.ndarray) -> tuple[float, np.ndarray]:
    q = np.abs(p) - half
    if np.all(q <= 0):  # inside: the nearest face
        axis = int(np.argmax(q))
        normal = np.zeros(3)
        normal[axis] = np.sign(p[axis]) or 1.0
        return float(q[axis]), normal
    outside = np.maximum(q, 0.0) * np.sign(p)
    return float(np.linalg.norm(outside)), outside / np.linalg.norm(outside)


def _sphere(p: np.ndarray, centre: np.ndarray, radius: float) -> tuple[float, np.ndarray]:
    offset = p - centre
    length = np.linalg.norm(offset)
    normal = offset / length if length > 0 else np.array([0.0, 0.0, 1.0])
    return float(length - radius), normal


def _cylinder(p: np.ndarray, radius: float, half_length: float) -> tuple[float, np.ndarray]:
    radial = np.array([p[0], p[1], 0.0])
    r = np.linalg.norm(radial)
    side = radial / r if r > 0 else np.array([1.0, 0.0, 0.0])
    d_side, d_cap = r - radius, abs(p[2]) - half_length
    cap = np.array([0.0, 0.0, np.sign(p[2]) or 1.0])
    if d_side <= 0 and d_cap <= 0:  # inside: the nearer of side and cap
        return (float(d_side), side) if d_side > d_cap else (float(d_cap), cap)
    outside = max(d_side, 0.0) * side + max(d_cap, 0.0) * cap
    return float(np.linalg.norm(outside)), outside / np.linalg.norm(outside)


def _cap(p: np.ndarray, radius: float, height: float) -> tuple[float, np.ndarray]:
    centre = np.array([0.0, 0.0, height - radius])
    d_sphere, n_sphere = _sphere(p, centre, radius)
    d_base = -p[2]  # the base plane z = 0, outward -z
    if d_sphere <= 0 and d_base <= 0:
        return (float(d_sphere), n_sphere) if d_sphere > d_base else (float(d_base), np.array([0.0, 0.0, -1.0]))
    if p[2] >= 0:  # above the base plane and outside the sphere: the curved surface is nearest
        return float(d_sphere), n_sphere
    return float(max(d_base, d_sphere)), np.array([0.0, 0.0, -1.0])  # below the base (an approximation)


def contact_force(
    depth: float, normal: np.ndarray, velocity: np.ndarray, stiffness: float, friction: float
) -> np.ndarray:
    """Force on the tip (N): ``stiffness × depth`` along the normal when ``depth`` > 0 (penetration),
    plus Coulomb friction ``friction × normal force`` against the tangential velocity."""
    if depth <= 0:
        return np.zeros(3)
    normal_force = stiffness * depth
    tangential = velocity - (velocity @ normal) * normal
    speed = np.linalg.norm(tangential)
    force = normal_force * normal
    if speed > 1e-6:
        force = force - friction * normal_force * tangential / speed
    return force
