"""Point contact against a surface: signed distance, normal, and a spring–friction force.

The simulated F/T sensor pushes a held pen's tip against the *true* surface with this model:
normal force from penetration (stiffness, N/m), Coulomb friction opposing the tip's sliding. Shapes
are the scene's, in their own frame: the primitives ``box`` (full sizes x, y, z; edges rounded by
``BOX_EDGE_RADIUS``), ``cylinder`` (radius, length along z, centred), ``sphere`` (radius) and
``sphere_cap`` (sphere radius, height; base disk at z = 0), exactly; and any triangle ``mesh``
(:class:`MeshSurface`), watertight or not. :func:`surface_distance` gives either as one function.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.meshes import Mesh, raycasting_scene, read_mesh

o3d = lazy.load("open3d")

Distance = Callable[[np.ndarray], tuple[float, np.ndarray]]  # shape-frame point -> (signed distance m, normal)

# m: a box's edges are broken (rounded), as a machined or folded box's are, so a tip pressed on
# one is pushed back along its bisector, not by a face it is not on.
BOX_EDGE_RADIUS = 0.001


CREASE_DEG = 30.0  # a mesh's faces meeting at more than this are an edge (a box's), not a tessellated curve


class MeshSurface:
    """Contact with a triangle mesh (shape frame): the nearest point on it (Open3D's closest-point
    query), its normal interpolated from the triangle's corner normals (smooth across a
    tessellated curve, so the force turns smoothly from one triangle to the next; sharp at an
    edge, :data:`CREASE_DEG`), and which side the point is on from the nearest triangle's own
    normal. A mesh need not be closed: its triangles' winding says where outside is, as for a
    patch or a scan with holes."""

    def __init__(self, mesh: Mesh):
        vertices, triangles = np.asarray(mesh[0], dtype=float), np.asarray(mesh[1], dtype=np.int64)
        if len(triangles) == 0:
            raise ValueError("a contact mesh needs at least one triangle")
        self.face_normals, self.corner_normals = corner_normals(vertices, triangles, CREASE_DEG)
        self._scene = raycasting_scene([(vertices, triangles)])

    def signed_distance(self, point: np.ndarray) -> tuple[float, np.ndarray]:
        """Distance (m; negative behind the surface) from ``point`` and the surface's normal there."""
        p = np.asarray(point, dtype=float)
        found = self._scene.compute_closest_points(o3d.core.Tensor(p[None].astype(np.float32)))
        nearest = found["points"].numpy()[0].astype(float)
        face = int(found["primitive_ids"].numpy()[0])
        u, v = found["primitive_uvs"].numpy()[0].astype(float)
        a, b, c = self.corner_normals[face]
        normal = (1.0 - u - v) * a + u * b + v * c
        length = np.linalg.norm(normal)
        normal = normal / length if length > 1e-12 else self.face_normals[face]
        offset = p - nearest
        distance = float(np.linalg.norm(offset))
        return (-distance if offset @ self.face_normals[face] < 0 else distance), normal


def corner_normals(vertices: np.ndarray, triangles: np.ndarray, crease_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The triangles' unit normals (m × 3) and their corners' (m × 3 × 3): at each corner, the
    area-weighted mean normal of the triangles round its vertex that turn less than
    ``crease_deg`` from this one (smooth shading that keeps a mesh's edges sharp)."""
    corners = vertices[triangles]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # |cross| = 2 × area
    length = np.linalg.norm(cross, axis=1)
    faces = np.divide(cross, length[:, None], out=np.zeros_like(cross), where=length[:, None] > 0)
    corner_vertex = triangles.ravel()
    corner_face = np.repeat(np.arange(len(triangles)), 3)
    by_vertex = np.argsort(corner_vertex, kind="stable")  # the corners grouped by their vertex
    counts = np.bincount(corner_vertex, minlength=len(vertices))
    starts = np.cumsum(counts) - counts
    per_corner = counts[corner_vertex]  # every corner pairs with each face round its vertex
    corner = np.repeat(np.arange(len(corner_vertex)), per_corner)
    rank = np.arange(len(corner)) - np.repeat(np.cumsum(per_corner) - per_corner, per_corner)
    other = corner_face[by_vertex[starts[corner_vertex[corner]] + rank]]
    alike = np.einsum("ij,ij->i", faces[corner_face[corner]], faces[other]) >= np.cos(np.radians(crease_deg))
    sums = np.zeros((len(corner_vertex), 3))
    np.add.at(sums, corner[alike], cross[other[alike]])
    norms = np.linalg.norm(sums, axis=1, keepdims=True)
    smooth = np.where(norms > 0, sums / np.where(norms > 0, norms, 1.0), faces[corner_face])
    return faces, smooth.reshape(-1, 3, 3)


def surface_distance(kind: str, size: dict) -> Distance:
    """The signed distance to a scene shape, as one function of a shape-frame point: exact for the
    primitives, a :class:`MeshSurface` for a ``mesh`` (``size``: its ``file`` and ``scale``)."""
    if kind == "mesh":
        vertices, triangles = read_mesh(size["file"])
        return MeshSurface((vertices * size["scale"], triangles)).signed_distance
    signed_distance(kind, size, np.zeros(3))  # a kind with no model is refused now, not at the first contact
    return partial(signed_distance, kind, size)


def signed_distance(kind: str, size: dict, point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance (m; negative inside) from ``point`` (shape frame) to a primitive's surface, and
    the outward normal of the nearest surface point."""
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
    raise ValueError(f"no contact model for {kind!r} surfaces (box, cylinder, sphere, sphere_cap, mesh)")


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
