"""Mapping 2D strokes onto a 3D surface, mesh or raw point cloud: the thesis's methods (§3.4).

The drawing plane is laid tangent to the surface at ``origin`` (the drawing's (0, 0)), its x axis
along ``x_axis`` projected onto the tangent plane; its normal n₀ is the projection direction.

- ``projective`` (baseline): each point dropped along −n₀ onto the surface; fails where the
  surface turns more than 90° away from n₀.
- ``EI-P``, ``EI-Q``, ``EI-B`` (Algorithm 1): walk from point to point: the 2D step, rotated by
  the minimal rotation taking n₀ to the local normal nᵢ, extends sᵢ along a local geometry fitted
  to the k = 150 nearest surface points (a plane by PCA, a quadratic, a bicubic B-spline); the
  result is snapped to the surface (a mesh's closest point; for a cloud, the local geometry
  fitted where it landed).
- ``G-RBF``: the same walk on a global implicit surface f(x) = 0 from radial basis functions
  (Carr et al.: on-surface points and points off the surface along the normals), marching in
  0.1 mm steps, each projected back onto f = 0 by Newton steps.
- ``G-BP``: the walk on a mesh reconstructed by ball pivoting (Open3D) from at most 50k points.
- ``SI``, ``II`` (§3.4.2): the surface segment around the origin unfolded by LSCM (libigl, two
  boundary vertices pinned at (0, 0) and (1, 0)), scaled to its 3D area and turned to the
  drawing's axes; a point takes the 3D position of its nearest unfolded vertex (SI) or is
  interpolated in the unfolded triangle that holds it (II). The segment must be a disc; a cloud
  is triangulated over its scanner's image first (Delaunay).

Multi-stroke drawings keep their layout: the walk goes from the origin to the first stroke and
from each stroke's end to the next one's start along straight 2D connectors, mapped but not drawn.
Each method returns the 3D points and the outward normals of every stroke, or raises
:class:`MappingError` with the reason.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy

from shokunin import lazy
from shokunin.skills.draw.strokes import Stroke, check
from shokunin.skills.geometry.meshes import Mesh, open3d_mesh, raycasting_scene
from shokunin.skills.geometry.registration import point_cloud
from shokunin.skills.geometry.transforms import (
    cross3,
    rotation_between,
    triangle_corners,
    triangle_normals_and_areas,
    unit,
)

o3d = lazy.load("open3d")

METHODS = ("projective", "EI-P", "EI-Q", "EI-B", "G-RBF", "G-BP", "SI", "II")
K_NEIGHBOURS = 150  # EI: the local geometry's support (docs/reference.md)
RBF_MARCH = 0.0001  # m: G-RBF's marching step
RBF_CENTRES = 1200  # on-surface centres of the global RBF (3 × as many constraints)
BP_MAX_POINTS = 50_000
UNFOLD_REACH = 1.5  # SI, II: a segment with a hole is cut to this many times the drawing's reach from its origin
MESH_SAMPLES_PER_M2 = 2.0e6  # a known mesh is sampled this densely for the local fits (2 per mm²)


class MappingError(ValueError):
    """A drawing that cannot be mapped with a method, and why."""


@dataclass
class MappedStroke:
    points: np.ndarray  # n × 3, m
    normals: np.ndarray  # n × 3, unit, outward
    source: np.ndarray  # n × 2: the 2D points they came from
    pen: str = "black"


@dataclass
class Mapping:
    method: str
    strokes: list[MappedStroke]
    seconds: float = 0.0
    connectors: list[np.ndarray] = field(default_factory=list)  # the mapped, undrawn moves between strokes


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation by the smallest angle taking unit vector ``a`` to unit vector ``b``
    (:func:`~shokunin.skills.geometry.transforms.rotation_between`); a normal turned over has none."""
    if a @ b < -1.0 + 1e-12:
        raise MappingError("the surface normal turned over (180° from the drawing plane's)")
    return rotation_between(a, b)


class TargetSurface:
    """A surface to draw on: a triangle mesh, or a raw point cloud (normals towards ``viewpoint``)."""

    def __init__(
        self, points: np.ndarray, normals: np.ndarray, mesh: Mesh | None = None, viewpoint: np.ndarray | None = None
    ):
        self.points, self.normals, self.mesh, self.viewpoint = points, normals, mesh, viewpoint
        self.tree = scipy.spatial.cKDTree(points)
        self.spacing = float(np.median(self.tree.query(points[:: max(1, len(points) // 2000)], k=2)[0][:, 1]))
        self._scene = raycasting_scene([mesh]) if mesh is not None else None
        self._bp: TargetSurface | None = None
        self._rbf: ImplicitRBF | None = None

    @classmethod
    def from_mesh(cls, mesh: Mesh, seed: int = 0) -> TargetSurface:
        legacy = open3d_mesh(mesh)
        area = legacy.get_surface_area()
        o3d.utility.random.seed(seed)
        cloud = legacy.sample_points_uniformly(
            int(min(max(area * MESH_SAMPLES_PER_M2, 5000), 400_000)), use_triangle_normal=True
        )
        return cls(np.asarray(cloud.points), np.asarray(cloud.normals), mesh)

    @classmethod
    def from_cloud(cls, points: np.ndarray, viewpoint: np.ndarray) -> TargetSurface:
        if len(points) < K_NEIGHBOURS:
            raise MappingError(
                f"a point cloud of {len(points)} points is too small to draw on (at least {K_NEIGHBOURS})"
            )
        cloud = point_cloud(points)
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
        cloud.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=float))
        return cls(np.asarray(points, dtype=float), np.asarray(cloud.normals), None, np.asarray(viewpoint, dtype=float))

    # -- queries -------------------------------------------------------------------------------

    def neighbours(self, point: np.ndarray, k: int = K_NEIGHBOURS) -> np.ndarray:
        return self.points[self.tree.query(point, k=min(k, len(self.points)))[1]]

    def normal_near(self, point: np.ndarray) -> np.ndarray:
        return self.normals[self.tree.query(point)[1]]

    def closest_on_mesh(self, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        found = self._scene.compute_closest_points(o3d.core.Tensor(np.asarray([point], dtype=np.float32)))
        return found["points"].numpy()[0].astype(float), found["primitive_normals"].numpy()[0].astype(float)

    def ball_pivoting(self) -> TargetSurface:
        """The surface reconstructed by ball pivoting (G-BP), as a mesh surface; cached."""
        if self._bp is None:
            self._bp = TargetSurface.from_mesh_exact(ball_pivoting_mesh(self.points, self.normals, self.spacing))
        return self._bp

    @classmethod
    def from_mesh_exact(cls, mesh: Mesh) -> TargetSurface:
        """A mesh surface whose samples are its vertices (a reconstructed, dense mesh)."""
        legacy = open3d_mesh(mesh)
        legacy.compute_vertex_normals()
        return cls(mesh[0], np.asarray(legacy.vertex_normals), mesh)

    def view_mesh(self) -> Mesh:
        """A depth cloud meshed as its scanner saw it (SI, II): the points binned on a grid over
        their directions from the viewpoint (one cell per point spacing), each cell's mean point a
        vertex, gaps inside filled by interpolation, two triangles per square of four cells.
        A scan is a height field over its image, so this is a disc: holes in the mask are
        filled, and only its largest 4-connected piece, opened to drop one-cell spurs, is kept."""
        from scipy import ndimage
        from scipy.interpolate import LinearNDInterpolator

        rays = self.points - self.viewpoint
        axis = unit(rays.mean(axis=0))
        x = unit(np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0]))
        depth = rays @ axis
        image = np.column_stack([rays @ x, rays @ np.cross(axis, x)]) / depth[:, None]
        pitch = 1.5 * self.spacing / float(np.median(depth))
        cell = np.floor((image - image.min(axis=0)) / pitch).astype(np.int64)
        shape = tuple(cell.max(axis=0) + 1)
        sums, counts = np.zeros((*shape, 3)), np.zeros(shape)
        np.add.at(sums, (cell[:, 0], cell[:, 1]), smoothed(self.points))
        np.add.at(counts, (cell[:, 0], cell[:, 1]), 1)
        seen = counts > 0
        mask = ndimage.binary_opening(ndimage.binary_fill_holes(seen))
        labels, count = ndimage.label(mask)
        if count == 0:
            raise MappingError("the point cloud covers no area of its scanner's image")
        mask = labels == 1 + int(np.argmax(ndimage.sum(mask, labels, range(1, count + 1))))
        grid = np.full((*shape, 3), np.nan)
        grid[seen] = sums[seen] / counts[seen][:, None]
        missing = mask & ~seen
        if missing.any():
            known = np.argwhere(seen)
            grid[missing] = LinearNDInterpolator(known, grid[seen])(np.argwhere(missing))
        mask &= np.isfinite(grid[..., 0])
        index = np.full(shape, -1)
        index[mask] = np.arange(mask.sum())
        i00, i10, i01, i11 = index[:-1, :-1], index[1:, :-1], index[:-1, 1:], index[1:, 1:]
        square = (i00 >= 0) & (i10 >= 0) & (i01 >= 0) & (i11 >= 0)
        triangles = np.vstack(
            [
                np.column_stack([i00[square], i10[square], i11[square]]),
                np.column_stack([i00[square], i11[square], i01[square]]),
            ]
        )
        mesh = open3d_mesh((grid[mask], triangles))
        _make_manifold(mesh, -np.tile(axis, (mask.sum(), 1)))  # facing the scanner
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles)

    def rbf(self) -> ImplicitRBF:
        if self._rbf is None:
            self._rbf = ImplicitRBF(self.points, self.normals)
        return self._rbf


def ball_pivoting_mesh(points: np.ndarray, normals: np.ndarray, spacing: float, seed: int = 0) -> Mesh:
    """A mesh over the points by ball pivoting, with radii of 1.5–4 × the point spacing, the
    points first smoothed onto their local planes (a scanner's depth noise would make it rough)."""
    rng = np.random.default_rng(seed)
    keep = rng.choice(len(points), BP_MAX_POINTS, replace=False) if len(points) > BP_MAX_POINTS else slice(None)
    cloud = point_cloud(smoothed(points)[keep])
    cloud.normals = o3d.utility.Vector3dVector(normals[keep])
    step = spacing * (np.sqrt(len(points) / BP_MAX_POINTS) if len(points) > BP_MAX_POINTS else 1.0)
    radii = o3d.utility.DoubleVector([1.5 * step, 2.5 * step, 4.0 * step])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(cloud, radii)
    _make_manifold(mesh, normals[keep])
    if len(mesh.triangles) == 0:
        raise MappingError("ball pivoting found no surface in the point cloud")
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def smoothed(points: np.ndarray, k: int = 30) -> np.ndarray:
    """Each point projected onto the PCA plane of its ``k`` nearest neighbours (one MLS step)."""
    neighbours = points[scipy.spatial.cKDTree(points).query(points, k=k, workers=-1)[1]]
    centres = neighbours.mean(axis=1)
    offsets = neighbours - centres[:, None]
    normals = np.linalg.eigh(offsets.transpose(0, 2, 1) @ offsets)[1][:, :, 0]
    return points - np.einsum("ni,ni->n", points - centres, normals)[:, None] * normals


def _make_manifold(mesh: o3d.geometry.TriangleMesh, normals: np.ndarray, rounds: int = 10) -> None:
    """Make a reconstructed mesh one oriented manifold piece, as the geodesic solver needs: each
    face turned to agree with its vertices' (outward) normals, faces dropped where two share a
    directed edge (a fold) or that pinch a vertex, and only the largest connected piece kept."""
    triangles = np.asarray(mesh.triangles).copy()
    vertices = np.asarray(mesh.vertices)
    faces, _ = triangle_normals_and_areas(*triangle_corners((vertices, triangles)))
    facing = np.einsum("ij,ij->i", faces, normals[triangles].sum(axis=1))
    triangles[facing < 0] = triangles[facing < 0][:, [0, 2, 1]]
    mesh.triangles = o3d.utility.Vector3iVector(triangles)
    for _ in range(rounds):
        triangles = np.asarray(mesh.triangles)
        directed = np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]).astype(np.int64)
        edge = directed[:, 0] * (int(directed.max(initial=0)) + 1) + directed[:, 1]  # one number an edge
        _, inverse, counts = np.unique(edge, return_inverse=True, return_counts=True)
        folded = (counts[inverse.ravel()] > 1).reshape(3, -1).any(axis=0)
        pinched = np.asarray(mesh.get_non_manifold_vertices())
        folded |= np.isin(triangles, pinched).any(axis=1)
        if not folded.any() and mesh.is_edge_manifold():
            break
        mesh.remove_triangles_by_mask(folded)
        mesh.remove_non_manifold_edges()
    clusters, sizes, _ = mesh.cluster_connected_triangles()
    if len(sizes):  # one surface: the largest piece
        mesh.remove_triangles_by_mask(np.asarray(clusters) != int(np.argmax(sizes)))
    mesh.remove_unreferenced_vertices()


# -- local geometries (EI) --------------------------------------------------------------------


class LocalFit:
    """A local geometry over neighbours, in their PCA frame (u, v along the surface, w along the
    normal, oriented as ``outward``): ``w = g(u, v)`` with g zero (plane), quadratic or a spline."""

    def __init__(self, neighbours: np.ndarray, outward: np.ndarray, kind: str):
        self.centre = neighbours.mean(axis=0)
        _, _, vt = np.linalg.svd(neighbours - self.centre, full_matrices=False)
        normal = vt[2] if vt[2] @ outward >= 0 else -vt[2]
        self.frame = np.column_stack([vt[0], cross3(normal, vt[0]), normal])  # u, v, w
        local = (neighbours - self.centre) @ self.frame
        u, v, w = local.T
        self.kind = kind
        if kind in ("quadratic", "bspline"):
            design = np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u)])
            self.coefficients = np.linalg.lstsq(design, w, rcond=None)[0]
        if kind == "bspline":  # smoothing set from the noise: the residual of the quadratic fit
            residual = w - design @ self.coefficients
            self.spline = scipy.interpolate.SmoothBivariateSpline(
                u, v, w, kx=3, ky=3, s=len(u) * max(float(residual @ residual) / len(u), 1e-14)
            )

    def height(self, u: float, v: float) -> tuple[float, float, float]:
        """g and its partial derivatives at (u, v)."""
        if self.kind == "plane":
            return 0.0, 0.0, 0.0
        if self.kind == "quadratic":
            a, b, c, d, e, f = self.coefficients
            return a * u * u + b * u * v + c * v * v + d * u + e * v + f, 2 * a * u + b * v + d, b * u + 2 * c * v + e
        g = float(self.spline.ev(u, v))
        return g, float(self.spline.ev(u, v, dx=1)), float(self.spline.ev(u, v, dy=1))

    def project(self, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The point of the local geometry over ``point`` (along w), and the normal there."""
        u, v, _ = (point - self.centre) @ self.frame
        g, gu, gv = self.height(u, v)
        on = self.centre + self.frame @ np.array([u, v, g])
        return on, unit(self.frame @ np.array([-gu, -gv, 1.0]))


# -- the global implicit surface (G-RBF) ------------------------------------------------------


class ImplicitRBF:
    """f(x) = Σ wⱼ |x − cⱼ|³ + a·x + b through f = 0 on the surface and f = ±ε off it along the normals."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, centres: int = RBF_CENTRES, seed: int = 0):
        from scipy.spatial.distance import cdist

        rng = np.random.default_rng(seed)
        pick = rng.choice(len(points), min(centres, len(points)), replace=False)
        p, n = points[pick], normals[pick]
        extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
        eps = 0.01 * extent
        self.centres = np.vstack([p, p + eps * n, p - eps * n])
        values = np.concatenate([np.zeros(len(p)), np.full(len(p), eps), np.full(len(p), -eps)])
        m = len(self.centres)
        poly = np.column_stack([self.centres, np.ones(m)])
        system = np.block([[cdist(self.centres, self.centres) ** 3, poly], [poly.T, np.zeros((4, 4))]])
        solution = np.linalg.solve(system, np.concatenate([values, np.zeros(4)]))
        self.weights, self.linear = solution[:m], solution[m:]
        # |x − c|² = |c'|² − 2 c'·x' + |x'|² about the centres' mean: one product a point, not a difference array
        self._middle = self.centres.mean(axis=0)
        self._centred = self.centres - self._middle
        self._squared = np.einsum("ij,ij->i", self._centred, self._centred)

    def value_and_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        y = x - self._middle
        r2 = self._squared - 2.0 * (self._centred @ y) + y @ y
        weighted = self.weights * np.sqrt(np.maximum(r2, 0.0))  # wⱼ rⱼ
        value = weighted @ r2 + self.linear[:3] @ x + self.linear[3]
        gradient = 3.0 * (weighted.sum() * y - weighted @ self._centred) + self.linear[:3]
        return float(value), gradient

    def project(self, x: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
        """``x`` moved onto f = 0 by Newton steps along the gradient; the unit normal there."""
        for _ in range(iterations):
            value, gradient = self.value_and_gradient(x)
            x = x - value * gradient / (gradient @ gradient)
        return x, unit(self.value_and_gradient(x)[1])


# -- mapping ----------------------------------------------------------------------------------


def map_strokes(
    strokes: list[Stroke],
    surface: TargetSurface,
    method: str,
    origin: np.ndarray,
    x_axis: tuple[float, float, float] = (1.0, 0.0, 0.0),
    connector_step: float = 0.002,
) -> Mapping:
    """Map a drawing with ``method`` (one of METHODS); the drawing's (0, 0) lands on the surface
    point nearest ``origin``."""
    if method not in METHODS:
        raise MappingError(f"unknown mapping method {method!r} (one of: {', '.join(METHODS)})")
    check(strokes)
    started = time.perf_counter()
    if method == "G-BP":
        surface = surface.ball_pivoting()
    s0, n0 = _start(surface, method, origin)
    x_axis = np.asarray(x_axis, dtype=float)
    u0 = x_axis - (x_axis @ n0) * n0
    if np.linalg.norm(u0) < 1e-9:
        raise MappingError("x_axis is along the surface normal at the origin: the drawing has no orientation")
    frame = np.column_stack([unit(u0), np.cross(n0, unit(u0)), n0])  # the drawing plane: x, y, normal
    if method == "projective":
        mapped = [_projective(stroke, surface, s0, frame) for stroke in strokes]
        return Mapping(method, mapped, time.perf_counter() - started)
    if method in ("SI", "II"):
        drawn = np.vstack([stroke.points for stroke in strokes])
        unfolding = Unfolding(surface, s0, frame, reach=UNFOLD_REACH * float(np.linalg.norm(drawn, axis=1).max()))
        mapped = [unfolding.map(stroke, interpolate=method == "II") for stroke in strokes]
        return Mapping(method, mapped, time.perf_counter() - started)
    walker = _walker(surface, method, frame[:, 2])
    mapping = Mapping(method, [])
    position, normal, at = s0, n0, np.zeros(2)
    for index, stroke in enumerate(strokes):
        connector = _straight(at, stroke.points[0], connector_step)
        path, normals = _walk(walker, connector, position, normal, frame, f"the move to stroke {index}")
        mapping.connectors.append(path)
        points, normals = _walk(walker, stroke.points, path[-1], normals[-1], frame, f"stroke {index}")
        mapping.strokes.append(MappedStroke(points, normals, stroke.points, stroke.pen))
        position, normal, at = points[-1], normals[-1], stroke.points[-1]
    mapping.seconds = time.perf_counter() - started
    return mapping


def _start(surface: TargetSurface, method: str, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if method == "G-RBF":
        return surface.rbf().project(np.asarray(origin, dtype=float))
    if surface.mesh is not None:  # on the mesh, with the normal of its local plane (not one facet's)
        point, facet_normal = surface.closest_on_mesh(origin)
        return point, LocalFit(surface.neighbours(point), facet_normal, "plane").frame[:, 2]
    return LocalFit(surface.neighbours(origin), surface.normal_near(origin), "plane").project(origin)


def _straight(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    count = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
    return a + np.linspace(0.0, 1.0, count + 1)[:, None] * (b - a)


Walker = Callable[[np.ndarray, np.ndarray, np.ndarray, str], tuple[np.ndarray, np.ndarray]]


def _walk(walker: Walker, path2d: np.ndarray, position, normal, frame, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The points and normals of a 2D path walked on the surface from ``position``."""
    points, normals = [position], [normal]
    for j in range(1, len(path2d)):
        position, normal = walker(position, normal, frame[:, :2] @ (path2d[j] - path2d[j - 1]), f"{where} point {j}")
        points.append(position)
        normals.append(normal)
    return np.array(points), np.array(normals)


def _walker(surface: TargetSurface, method: str, n0: np.ndarray) -> Walker:
    """One step of Algorithm 1 for a method: from ``position`` (normal ``normal``), the drawing
    plane's ``step`` (3D, in the plane at the origin) → the next point and its normal."""
    kind = {"EI-P": "plane", "EI-Q": "quadratic", "EI-B": "bspline", "G-BP": "plane"}.get(method)

    last: dict[str, object] = {"stuck": 0}  # a cloud's fit where the last step landed; steps without progress

    def snapped(point: np.ndarray, step: np.ndarray, where: str, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if surface.mesh is not None:
            on, normal = surface.closest_on_mesh(point)
            # past the surface's border the snap falls back onto the border: no progress, twice
            # running (once is an edge of a solid being turned)
            last["stuck"] = last["stuck"] + 1 if np.linalg.norm(on - start) < 0.25 * np.linalg.norm(step) else 0
            if last["stuck"] >= 2 or np.linalg.norm(on - point) > max(3 * np.linalg.norm(step), 0.002):
                raise MappingError(f"{where}: the stroke leaves the surface")
            return on, normal
        nearest = surface.tree.query(point)[0]
        if nearest > max(4 * surface.spacing, 0.004):
            raise MappingError(
                f"{where}: the stroke leaves the point cloud ({nearest * 1000:.1f} mm from its nearest point)"
            )
        fit = LocalFit(surface.neighbours(point), surface.normal_near(point), kind)
        on, normal = fit.project(point)
        last.update(fit=fit, at=on)
        return on, normal

    def local(position, normal, step, where):
        if method == "G-BP":  # on the reconstructed mesh, with its own normal
            return snapped(position + minimal_rotation(n0, normal) @ step, step, where, position)
        fit = last["fit"] if last.get("at") is position else LocalFit(surface.neighbours(position), normal, kind)
        moved = position + minimal_rotation(n0, fit.project(position)[1]) @ step
        if kind != "plane":
            moved = fit.project(moved)[0]  # along the local curved geometry
        return snapped(moved, step, where, position)

    def rbf(position, normal, step, where):
        implicit = surface.rbf()
        count = max(1, int(np.ceil(np.linalg.norm(step) / RBF_MARCH)))
        for _ in range(count):
            position, normal = implicit.project(position + minimal_rotation(n0, normal) @ (step / count), iterations=1)
        nearest = surface.tree.query(position)[0]
        if nearest > max(4 * surface.spacing, 0.004):
            raise MappingError(
                f"{where}: the stroke leaves the surface ({nearest * 1000:.1f} mm from the nearest point)"
            )
        return position, normal

    return rbf if method == "G-RBF" else local


def _projective(stroke: Stroke, surface: TargetSurface, s0: np.ndarray, frame: np.ndarray) -> MappedStroke:
    """Drop each point along −n₀ from the drawing plane onto the surface (the baseline)."""
    n0 = frame[:, 2]
    lift = 1.0  # m above the origin, beyond any surface we draw on
    above = s0 + stroke.points @ frame[:, :2].T + lift * n0
    points, normals = [], []
    if surface.mesh is not None:
        rays = np.hstack([above, np.tile(-n0, (len(above), 1))]).astype(np.float32)
        hits = surface._scene.cast_rays(o3d.core.Tensor(rays))
        t = hits["t_hit"].numpy()
        hit_normals = hits["primitive_normals"].numpy().astype(float)
        for j in range(len(above)):
            if not np.isfinite(t[j]):
                raise MappingError(f"point {j}: the projection misses the surface")
            points.append(above[j] - t[j] * n0)
            normals.append(hit_normals[j])
    else:
        along = surface.points @ n0
        planar = scipy.spatial.cKDTree(surface.points @ frame[:, :2])  # the cloud seen along the projection direction
        for j, start in enumerate(above):
            near = np.array(planar.query_ball_point(start @ frame[:, :2], 1.5 * surface.spacing), dtype=np.int64)
            if len(near) == 0:
                raise MappingError(f"point {j}: the projection misses the point cloud")
            top = near[np.argmax(along[near])]
            fit = LocalFit(surface.neighbours(surface.points[top]), surface.normals[top], "plane")
            normal = fit.frame[:, 2]
            depth = ((start - fit.centre) @ normal) / (n0 @ normal)
            points.append(start - depth * n0)
            normals.append(normal)
    normals = np.array(normals)
    turned = np.flatnonzero(normals @ n0 <= 0.0)
    if len(turned):
        raise MappingError(f"point {turned[0]}: the surface normal is more than 90° from the projection direction")
    return MappedStroke(np.array(points), normals, stroke.points, stroke.pen)


# -- conformal (SI, II) -----------------------------------------------------------------------


class Unfolding:
    """The surface segment around the origin unfolded by LSCM, scaled and turned to the drawing's axes."""

    MAX_EDGE = 0.0015  # m: the segment is subdivided to this before unfolding (SI takes vertices)

    def __init__(self, surface: TargetSurface, s0: np.ndarray, frame: np.ndarray, reach: float = np.inf):
        """``reach`` (m): how far from the origin the drawing goes; when the whole segment facing
        it is not a disc (a hole in it), the part within ``reach`` is unfolded instead."""
        import igl

        mesh = surface.mesh if surface.mesh is not None else surface.view_mesh()  # a scan's: as dense as its points
        vertices, triangles = _segment(mesh, s0, frame[:, 2])
        loops, euler = _topology(triangles)
        if (len(loops) != 1 or euler != 1) and np.isfinite(reach):
            vertices, triangles = _segment(mesh, s0, frame[:, 2], reach=reach)
            loops, euler = _topology(triangles)
        if len(loops) != 1 or euler != 1:
            raise MappingError(
                f"LSCM needs a disc: the surface segment has {len(loops)} boundary loops "
                f"and Euler characteristic {euler}"
            )
        if surface.mesh is not None:
            vertices, triangles = _subdivided(vertices, triangles, self.MAX_EDGE)
            loops, _ = _topology(triangles)
        loop = np.asarray(loops[0])
        pinned = np.array([loop[0], loop[len(loop) // 2]], dtype=np.int64)
        uv, _ = igl.lscm(vertices, triangles, pinned, np.array([[0.0, 0.0], [1.0, 0.0]]))
        flat = np.column_stack([uv, np.zeros(len(uv))])
        area_3d = triangle_normals_and_areas(*triangle_corners((vertices, triangles)))[1].sum()
        area_uv = triangle_normals_and_areas(*triangle_corners((flat, triangles)))[1].sum()
        uv = uv * np.sqrt(area_3d / area_uv)
        # the origin's place and the drawing's x axis in the unfolding
        scene = raycasting_scene([(vertices, triangles)])
        found = scene.compute_closest_points(o3d.core.Tensor(np.asarray([s0], dtype=np.float32)))
        face = int(found["primitive_ids"].numpy()[0])
        b = found["primitive_uvs"].numpy()[0].astype(float)
        bary = np.array([1 - b[0] - b[1], b[0], b[1]])
        corners = triangles[face]
        origin_uv = bary @ uv[corners]
        edge_3d = np.column_stack(
            [vertices[corners[1]] - vertices[corners[0]], vertices[corners[2]] - vertices[corners[0]]]
        )
        edge_uv = np.column_stack([uv[corners[1]] - uv[corners[0]], uv[corners[2]] - uv[corners[0]]])
        jacobian = edge_uv @ np.linalg.pinv(edge_3d)  # 3D tangent -> uv
        x_uv, y_uv = jacobian @ frame[:, 0], jacobian @ frame[:, 1]
        angle = np.arctan2(x_uv[1], x_uv[0])
        turn = np.array([[np.cos(-angle), -np.sin(-angle)], [np.sin(-angle), np.cos(-angle)]])
        uv = (uv - origin_uv) @ turn.T
        if (turn @ x_uv)[0] * (turn @ y_uv)[1] - (turn @ x_uv)[1] * (turn @ y_uv)[0] < 0:
            uv[:, 1] = -uv[:, 1]  # the unfolding came out mirrored
        legacy = open3d_mesh((vertices, triangles))
        legacy.compute_vertex_normals()
        self.vertices, self.triangles, self.uv = vertices, triangles, uv
        self.vertex_normals = np.asarray(legacy.vertex_normals)
        self.uv_tree = scipy.spatial.cKDTree(uv)
        self.face_tree = scipy.spatial.cKDTree(uv[triangles].mean(axis=1))

    def map(self, stroke: Stroke, interpolate: bool) -> MappedStroke:
        points, normals = [], []
        for j, c in enumerate(stroke.points):
            if not interpolate:
                distance, vertex = self.uv_tree.query(c)
                if distance > 2 * self.MAX_EDGE:
                    raise MappingError(f"point {j}: the stroke leaves the unfolded surface")
                points.append(self.vertices[vertex])
                normals.append(self.vertex_normals[vertex])
                continue
            for face in self.face_tree.query(c, k=min(12, len(self.triangles)))[1]:
                corners = self.triangles[face]
                a, b, cc = self.uv[corners]
                matrix = np.column_stack([b - a, cc - a])
                if abs(np.linalg.det(matrix)) < 1e-18:
                    continue
                l1, l2 = np.linalg.solve(matrix, c - a)
                bary = np.array([1 - l1 - l2, l1, l2])
                if np.all(bary >= -1e-9):
                    points.append(bary @ self.vertices[corners])
                    normals.append(unit(bary @ self.vertex_normals[corners]))
                    break
            else:
                raise MappingError(f"point {j}: the stroke leaves the unfolded surface")
        return MappedStroke(np.array(points), np.array(normals), stroke.points, stroke.pen)


def _topology(triangles: np.ndarray) -> tuple[list, int]:
    """A mesh's boundary loops and Euler characteristic (a disc: one loop, 1)."""
    import igl

    edges = len(
        np.unique(
            np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1), axis=0
        )
    )
    return igl.boundary_loop_all(triangles), len(np.unique(triangles)) - edges + len(triangles)


def _segment(mesh: Mesh, s0: np.ndarray, n0: np.ndarray, max_angle_deg: float = 70.0, reach: float = np.inf) -> Mesh:
    """The faces joined by edges to the one under ``s0`` whose normals stay within
    ``max_angle_deg`` of n₀, and whose corners lie within ``reach`` of s₀: the part of the
    surface the drawing faces."""
    vertices, triangles = mesh
    a, b, c = triangle_corners(mesh)
    normals, _ = triangle_normals_and_areas(a, b, c)
    near = np.linalg.norm(vertices - s0, axis=1) <= reach
    facing = (normals @ n0 > np.cos(np.radians(max_angle_deg))) & near[triangles].all(axis=1)
    start = int(np.argmin(np.linalg.norm((a + b + c) / 3 - s0, axis=1) + np.where(facing, 0.0, np.inf)))
    by_edge: dict[tuple[int, int], list[int]] = {}
    for face in np.flatnonzero(facing):
        corners = triangles[face]
        for i in range(3):
            edge = tuple(sorted((int(corners[i]), int(corners[(i + 1) % 3]))))
            by_edge.setdefault(edge, []).append(int(face))
    keep, frontier = {start}, [start]
    while frontier:
        corners = triangles[frontier.pop()]
        for i in range(3):
            for other in by_edge.get(tuple(sorted((int(corners[i]), int(corners[(i + 1) % 3])))), ()):
                if other not in keep:
                    keep.add(other)
                    frontier.append(other)
    faces = triangles[sorted(keep)]
    used, remap = np.unique(faces, return_inverse=True)
    return vertices[used], remap.reshape(-1, 3)


def _subdivided(vertices: np.ndarray, triangles: np.ndarray, max_edge: float) -> Mesh:
    legacy = open3d_mesh((vertices, triangles))
    while True:
        v, t = np.asarray(legacy.vertices), np.asarray(legacy.triangles)
        longest = max(np.linalg.norm(v[t[:, i]] - v[t[:, (i + 1) % 3]], axis=1).max() for i in range(3))
        if longest <= max_edge or len(t) > 400_000:
            return v.copy(), t.copy()
        legacy = legacy.subdivide_midpoint(1)
