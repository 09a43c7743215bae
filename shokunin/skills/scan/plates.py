"""Synthetic metal plates and a simulated depth scanner for the scan workflow (thesis §4.4, §4.6).

Two kinds of plate, both long thin strips made from a flat blank of thickness h:

* **CFP**, curved flat plates: a blank l × w × h (l 200 ± 50 mm, w 10 ± 5 mm, h 2 ± 1 mm) whose
  length is laid along a random B-spline centreline (degree 3–5, key points evenly along it with
  lateral offsets of up to 10…40 mm, mostly out of the plate's plane), the cross-section carried
  by a rotation-minimising frame with a smooth twist of up to 30°: a bent metal strip. The
  centreline is a graph over its chord, so the strip never runs into itself, and it bends no
  tighter than ``MIN_BEND_RADIUS``.
* **CLAP**, curved linear array plates (Fig. 4.6): a row of overlapping discs, or of rings
  (discs with a hole each), fused into one plate and morphed by radial basis functions
  (thin-plate spline) of its mid-surface: 3–6 control points along the plate move up to 20 mm
  (out of its plane; edgewise a sixth as far) and turn their neighbourhood up to 30° about the
  length (twist), 30° about the width (bend) and 5° about the normal (edgewise). Either solid is
  its mid-surface offset ± h/2 along the normals, so the thickness stays h.

The ground truth ignores the thickness (thesis footnote 3): 2048 Poisson-disk points of the
plate's *mid-surface*, so that a single view of one face can cover the plate (Table 4.1's
single-view coverage reaches 0.96). The scanner's points lie on the faces, h/2 off the
mid-surface; :meth:`Plate.coverage` allows for that.

The scanner is a pinhole depth camera (:class:`~shokunin.skills.geometry.camera.Camera`, made from
a field of view) ray cast with Open3D (eq. 4.3e, f(x, Ω); :func:`~shokunin.skills.geometry.raycast.raycast`):
the first hit of each pixel's ray among several meshes (the plate and occluders such as the robot's links). A
plate point is captured when the acute angle between its normal, as a line, and the line of sight
is within ψ̄ (Fig. 4.4b, Algorithm 3). The partial view then loses points (missing data, at random
or in patches: shiny metal), gains outliers (wrong depths along their rays) and Gaussian depth
noise (Fig. 4.4c). Several views merged, each with a random registration error, make a
multi-view cloud. All randomness comes from a passed ``np.random.Generator``; shapes of the
dataset are seeded from (kind, split, index) so that train and test never share one.

Everything is in metres and radians; clouds are n × 3 world-frame points; poses are ``pin.SE3``
``world_T_frame`` (a camera's: z along the optical axis, x right, y down); meshes are Open3D
(legacy) triangle meshes or the ``(vertices, triangles)`` pairs of :mod:`.meshes`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d
import pinocchio as pin
from scipy.interpolate import BSpline, RBFInterpolator
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, cKDTree
from scipy.spatial.transform import Rotation

from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.geometry.meshes import Mesh, open3d_mesh
from shokunin.skills.geometry.raycast import Hits, raycast
from shokunin.skills.geometry.scanner import SHINY_METAL, Material, within_psi
from shokunin.skills.geometry.transforms import rigid, rotated, transformed, unit

KINDS = ("cfp", "clap")
SPLITS = ("train", "test")
GROUND_TRUTH_POINTS = 2048  # thesis: the PCN's complete clouds

CFP_LENGTH = (0.15, 0.25)  # m: 200 ± 50 mm
CFP_WIDTH = (0.005, 0.015)  # m: 10 ± 5 mm
THICKNESS = (0.001, 0.003)  # m: 2 ± 1 mm (CFP and CLAP)
CFP_OFFSET = (0.01, 0.04)  # m: the largest lateral offset of a shape's key points (docs/reference.md: ±10…40 mm)
CFP_TWIST = np.radians(30.0)  # rad: the most the cross-section turns about the length
MIN_BEND_RADIUS = 0.02  # m: a CFP's centreline bends no tighter (well above half its width)
SECTION_STEP = 0.001  # m between a CFP's cross-sections
CFP_ACROSS = 4  # segments across a CFP's width

CLAP_LENGTH = (0.15, 0.25)  # m: the blank's length before morphing
CLAP_ELEMENT = (0.01, 0.02)  # m: a disc's or ring's diameter (the plate's width)
CLAP_PITCH = (0.75, 0.9)  # element pitch over diameter: neighbours overlap, so the row is one plate
CLAP_HOLE = (0.35, 0.55)  # a ring's hole radius over its outer radius
CLAP_MOVE = 0.02  # m: how far a morphing control point moves (thesis §4.6.1)
CLAP_TURN = np.radians([30.0, 30.0, 5.0])  # rad: its turn about the length, width and normal (docs/reference.md)
CLAP_STRETCH = (0.85, 1.2)  # a morph that stretches or shrinks an edge of the blank beyond these is drawn again
CLAP_EDGE = 0.0005  # m between outline points of a CLAP blank
CLAP_FILL = 0.0009  # m between its interior points

PSI = SHINY_METAL.psi  # rad: the visibility threshold ψ̄ of the thesis's simulation (75°)
ROTATION_ERROR = np.radians(1.0)  # rad: a training view's misalignment at most, turned about its centroid ...
TRANSLATION_ERROR = 0.0015  # m: ... and shifted (AR markers on the hand: a millimetre or two, about a degree)
CAMERA_DISTANCE = 0.4  # m from the plate (thesis)
COVERAGE_VOXEL = 0.001  # m: the ground truth is voxelised this finely for coverage (docs/reference.md)
COVERAGE_TOLERANCE = 0.001  # m: a ground-truth point is covered with an observed point this close

VIEWS_PER_SHAPE = 10  # thesis: 10 single-view and 10 multi-view partial clouds a shape (view 0…9)
MULTI_VIEWS = (2, 4)  # views merged into a multi-view training cloud
TRAINING_PSI = np.radians([60.0, 75.0])  # rad: ψ̄ of a training view, drawn in this range (coverage near Table 4.1's)
TRAINING_RESOLUTION = (320, 240)  # a training camera's pixels: about 1 mm apart on the plate, like a finer scanner
TRAINING_DISTANCE = (CAMERA_DISTANCE - 0.05, CAMERA_DISTANCE + 0.05)  # m: a training camera from the plate
TRAINING_SHIFT = 0.05  # m: a training plate's centre lies within this of the world origin (each axis)
MIN_VIEW_POINTS = 100  # a training view showing fewer plate points is taken again from elsewhere
GRIP_DEPTH = 0.01  # m: a hand holds a plate this far in from its end
SHEET_RADIUS = 0.015  # m: a mesh part's sheet direction at its end, from its points this near (PCA)
SECTION_SLAB = 0.002  # m: its section at the grasp, the points this near the tcp along the tool axis


@dataclass(frozen=True, eq=False)
class Plate:
    """A synthetic plate: its closed mesh (vertex normals computed; the scanner uses the
    triangles' normals) and its ground truth, 2048 Poisson-disk points of its mid-surface."""

    kind: str  # "cfp" or "clap"
    mesh: o3d.geometry.TriangleMesh  # m, closed
    ground_truth: np.ndarray  # (2048, 3) m, read-only
    thickness: float = 0.0  # m: h; the faces lie h/2 either side of the ground truth
    length: float = 0.0  # m: the flat blank's length (a CLAP's morph stretches it a little)
    width: float = 0.0  # m: the blank's width (a CLAP's element diameter)
    midsurface: o3d.geometry.TriangleMesh | None = None  # the thin surface the ground truth samples

    def transformed(self, pose: pin.SE3) -> Plate:
        """The plate moved by ``pose``, with its own copies of the meshes."""
        matrix = rigid(pose, "pose").homogeneous
        mesh = o3d.geometry.TriangleMesh(self.mesh).transform(matrix)
        mid = None if self.midsurface is None else o3d.geometry.TriangleMesh(self.midsurface).transform(matrix)
        truth = _frozen(transformed(self.ground_truth, pose))
        return Plate(self.kind, mesh, truth, self.thickness, self.length, self.width, mid)

    def coverage(self, observed: np.ndarray, tolerance: float = COVERAGE_TOLERANCE) -> float:
        """The share of the ground truth that ``observed`` (the scanner's points, on the faces)
        covers: :func:`coverage` allowing for the faces' h/2 offset from the mid-surface."""
        return coverage(self.ground_truth, observed, tolerance, self.thickness)


def cfp(rng: np.random.Generator) -> Plate:
    """A random curved flat plate (module docstring), centred at the origin, its chord along x."""
    length, width, thickness = rng.uniform(*CFP_LENGTH), rng.uniform(*CFP_WIDTH), rng.uniform(*THICKNESS)
    along = np.linspace(0.0, length, int(np.ceil(length / SECTION_STEP)) + 1)
    across = np.linspace(-width / 2, width / 2, CFP_ACROSS + 1)
    index = np.arange(len(along) * len(across)).reshape(len(along), len(across))
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    triangles = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    centres, frames = _bent_centreline(rng, along, int(rng.integers(3, 6)))
    middle = (centres[:, None, :] + across[None, :, None] * frames[:, None, :, 1]).reshape(-1, 3)
    return _plate("cfp", middle, triangles, thickness, rng, length, width)


def clap(rng: np.random.Generator, element: str | None = None) -> Plate:
    """A random curved linear array plate of ``element`` "disc" or "ring" (drawn if None),
    centred at the origin, its length along x."""
    if element is None:
        element = ("disc", "ring")[int(rng.integers(2))]
    if element not in ("disc", "ring"):
        raise ValueError(f"unknown CLAP element {element!r} (disc, ring)")
    radius = rng.uniform(*CLAP_ELEMENT) / 2
    pitch = 2 * radius * rng.uniform(*CLAP_PITCH)
    count = max(2, round((rng.uniform(*CLAP_LENGTH) - 2 * radius) / pitch) + 1)
    hole = radius * rng.uniform(*CLAP_HOLE) if element == "ring" else 0.0
    thickness = rng.uniform(*THICKNESS)
    centres = (np.arange(count) - (count - 1) / 2) * pitch
    blank, triangles = _array_blank(centres, radius, hole)
    length = (count - 1) * pitch + 2 * radius
    edges = _edges(triangles)
    flat = np.linalg.norm(blank[edges[:, 0]] - blank[edges[:, 1]], axis=1)
    while True:
        middle = _rbf_morph(rng, length)(np.column_stack([blank, np.zeros(len(blank))]))
        stretch = np.linalg.norm(middle[edges[:, 0]] - middle[edges[:, 1]], axis=1) / flat
        if CLAP_STRETCH[0] <= stretch.min() and stretch.max() <= CLAP_STRETCH[1]:
            return _plate("clap", middle, triangles, thickness, rng, length, 2 * radius)


def plate(kind: str, split: str, index: int) -> Plate:
    """Shape ``index`` of a dataset split ("train" or "test"), the same every call (a copy the
    caller may move); its generator is seeded from (kind, split, index), so the splits share no shape."""
    return _shape(kind, split, index).transformed(pin.SE3.Identity())


def part(spec: str, scale: float = 1.0) -> Plate:
    """A workpiece to scan: ``cfp:K`` or ``clap:K``, test shape K (the bench's), or a mesh file
    (.stl, .ply, .obj) in units of ``scale`` m, centred, its ground truth 2048 Poisson-disk points
    of its surface (a solid, not a thin plate: thickness 0)."""
    kind, _, index = spec.partition(":")
    if kind in KINDS and index.isdigit():
        return plate(kind, "test", int(index))
    mesh = o3d.io.read_triangle_mesh(spec)
    if len(mesh.triangles) == 0:
        raise ValueError(f"{spec}: no triangles in the mesh file")
    mesh.scale(scale, np.zeros(3))
    mesh.translate(-mesh.get_axis_aligned_bounding_box().get_center())
    mesh.compute_vertex_normals()
    o3d.utility.random.seed(0)
    truth = np.asarray(mesh.sample_points_poisson_disk(GROUND_TRUTH_POINTS).points)
    extent = np.sort(mesh.get_axis_aligned_bounding_box().get_extent())
    return Plate("mesh", mesh, _frozen(truth), 0.0, float(extent[2]), float(extent[1]))


def bracket(
    legs: int = 2,
    length: float = 0.18,
    width: float = 0.016,
    height: float = 0.052,
    sheet: float = 0.002,
    bend: float = 0.003,
) -> o3d.geometry.TriangleMesh:
    """A bracket bent from a strip of sheet (``width`` wide, ``sheet`` thick): a base ``length``
    long with ``legs`` standing up ``height`` at its ends (1: an L, 2: a U), bent 90° about
    ``bend`` (the centreline's radius), as a closed mesh, outside ``length`` × ``width`` ×
    ``height``, the base along x, the legs up z: a part that is no thin plate, to scan as a user's
    mesh (issue 38's 180 × 16 × 52 mm)."""
    if legs not in (1, 2):
        raise ValueError(f"a bracket has 1 leg (an L) or 2 (a U), got {legs}")
    half = sheet / 2
    left, right, bottom = -length / 2 + half, length / 2 - half, half
    corners = [(left, height), (left, bottom), (right, bottom)] + ([(right, height)] if legs == 2 else [])
    if legs == 1:
        corners[-1] = (length / 2, bottom)  # the base ends in its cut edge
    corners = np.array(corners)
    path = [corners[0]]
    for before, corner, after in zip(corners, corners[1:], corners[2:]):
        u, v = unit(before - corner), unit(after - corner)
        centre = corner + bend * (u + v)  # a right angle: the arc meets each side `bend` from the corner
        start, end = np.arctan2(*(corner + bend * u - centre)[::-1]), np.arctan2(*(corner + bend * v - centre)[::-1])
        turn = (end - start + np.pi) % (2 * np.pi) - np.pi
        angles = start + turn * np.linspace(0.0, 1.0, 9)
        path += list(centre + bend * np.column_stack([np.cos(angles), np.sin(angles)]))
    path.append(corners[-1])
    line = [path[0]]
    for a, b in zip(path, path[1:]):
        steps = max(1, int(np.ceil(np.linalg.norm(b - a) / SECTION_STEP)))
        line += [a + (b - a) * k / steps for k in range(1, steps + 1)]
    line = np.array(line)  # the centreline in the x–z plane
    tangent = np.gradient(line, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    section = [(-half, -width / 2), (half, -width / 2), (half, width / 2), (-half, width / 2)]
    vertices = np.stack(
        [
            np.column_stack([(line + off * normal)[:, 0], np.full(len(line), y), (line + off * normal)[:, 1]])
            for off, y in section
        ],
        axis=1,
    ).reshape(-1, 3)  # station i, section corner k: vertex 4i + k
    triangles = []
    for i in range(len(line) - 1):
        for k in range(4):
            a, b = 4 * i + k, 4 * i + (k + 1) % 4
            triangles += [(a, b + 4, b), (a, a + 4, b + 4)]
    last = 4 * (len(line) - 1)
    triangles += [(0, 1, 2), (0, 2, 3), (last, last + 2, last + 1), (last, last + 3, last + 2)]
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))
    mesh.orient_triangles()
    return mesh.compute_triangle_normals()


def end_grasp(plate: Plate, depth: float = GRIP_DEPTH) -> pin.SE3:
    """hand_T_plate for a hand holding the plate by one end, ``depth`` in from it: the fingers
    close across its thickness (its least principal axis), the plate running on along the tool
    axis (its greatest)."""
    points = plate.ground_truth
    centre = points.mean(axis=0)
    if plate.kind == "mesh":
        return _sheet_grasp(points, centre, depth)
    _, vectors = np.linalg.eigh(np.cov((points - centre).T))
    along, normal = vectors[:, 2], vectors[:, 0]
    end = points[np.argmin((points - centre) @ along)]
    tcp_in_plate = pin.SE3(np.column_stack([np.cross(normal, along), normal, along]), end + depth * along)
    return tcp_in_plate.inverse()


def _sheet_grasp(points: np.ndarray, centre: np.ndarray, depth: float) -> pin.SE3:
    """A mesh part's end grasp, which need not be a flat plate (a bent bracket's principal axes
    are not its sheet's: the fingers would close on air beside a leg, the palm over its face).
    The end is the surface point farthest from the centre (a strip's tip, a leg's top); the
    fingers close across the sheet there (the least principal axis of the points within
    SHEET_RADIUS), the tool axis points into the part along the sheet (towards the centre), and
    the tcp sits ``depth`` in, in the middle of the sheet's section there."""
    end = points[np.argmax(np.linalg.norm(points - centre, axis=1))]
    local = points[np.linalg.norm(points - end, axis=1) <= SHEET_RADIUS]
    normal = np.linalg.eigh(np.cov((local - local.mean(axis=0)).T))[1][:, 0]
    along = unit((centre - end) - ((centre - end) @ normal) * normal)
    rotation = np.column_stack([np.cross(normal, along), normal, along])
    tcp = end + depth * along
    section = (points - tcp) @ rotation  # across, normal, along
    section = section[(np.abs(section[:, 2]) <= SECTION_SLAB) & (np.abs(section[:, 1]) <= SHEET_RADIUS / 2)]
    if len(section):
        tcp = tcp + rotation[:, :2] @ ((section[:, :2].min(axis=0) + section[:, :2].max(axis=0)) / 2)
    return pin.SE3(rotation, tcp).inverse()


def visible_mask(hits: Hits, camera: Camera, psi: float = PSI, mesh: int = 0) -> np.ndarray:
    """Which hits are on mesh ``mesh`` and seen within ψ̄ of their normal (as a line): bool (k,)."""
    if not 0.0 <= psi <= np.pi / 2:
        raise ValueError(f"the visibility threshold ψ̄ is in [0, π/2] rad, got {psi}")
    return (hits.mesh == mesh) & within_psi(hits.points, hits.normals, camera.pose.translation, psi)


def visible(hits: Hits, camera: Camera, psi: float = PSI, mesh: int = 0) -> np.ndarray:
    """The points of mesh ``mesh`` seen within ψ̄ (k × 3, world)."""
    return hits.points[visible_mask(hits, camera, psi, mesh)]


def partial_view(
    mesh: o3d.geometry.TriangleMesh | Mesh,
    camera: Camera,
    rng: np.random.Generator,
    material: Material = SHINY_METAL,
    occluders: Sequence[o3d.geometry.TriangleMesh | Mesh] = (),
) -> np.ndarray:
    """The scanner's cloud of ``mesh`` (world, k × 3) with ``occluders`` in the way, as its
    ``material`` looks (:class:`~shokunin.skills.geometry.scanner.Material`: seen within ψ̄, some
    points lost, outliers, depth noise)."""
    hits = raycast([mesh, *occluders], camera)
    on_plate = hits.mesh == 0
    points, normals = hits.points[on_plate], hits.normals[on_plate]
    eye = camera.pose.translation
    return material.render(points[material.seen(points, normals, eye)], eye, rng)


def merge_views(
    views: Sequence[np.ndarray],
    rng: np.random.Generator,
    rotation_error: float = ROTATION_ERROR,
    translation_error: float = TRANSLATION_ERROR,
) -> np.ndarray:
    """The views (world, each k × 3) stacked into one cloud, each first turned by
    ``rotation_error`` rad about a random axis through its centroid and shifted by
    ``translation_error`` m in a random direction: a registration's error."""
    if rotation_error < 0 or translation_error < 0:
        raise ValueError(f"registration errors are ≥ 0, got {rotation_error} rad, {translation_error} m")
    merged = []
    for view in views:
        view = _points(view, "a view")
        axis, shift = unit(rng.normal(size=3)), unit(rng.normal(size=3)) * translation_error
        centre = view.mean(axis=0) if len(view) else np.zeros(3)
        turn = Rotation.from_rotvec(axis * rotation_error).as_matrix()
        merged.append(view + shift if rotation_error == 0 else rotated(view - centre, turn) + centre + shift)
    return np.vstack(merged) if merged else np.zeros((0, 3))


def coverage(
    ground_truth: np.ndarray, observed: np.ndarray, tolerance: float = COVERAGE_TOLERANCE, thickness: float = 0.0
) -> float:
    """The share of ``ground_truth``, voxelised at 1 mm (one of its points kept a voxel), with
    an ``observed`` point within ``tolerance``; with a ``thickness`` the ground truth is a
    mid-surface and the observed points lie h/2 off it, so the radius is √(tolerance² + (h/2)²)."""
    truth, observed = _points(ground_truth, "ground_truth"), _points(observed, "observed")
    if len(truth) == 0:
        raise ValueError("coverage needs a ground truth with points")
    if tolerance <= 0 or thickness < 0:
        raise ValueError(f"coverage needs tolerance > 0 and thickness ≥ 0 m, got {tolerance}, {thickness}")
    _, first = np.unique(np.floor(truth / COVERAGE_VOXEL).astype(np.int64), axis=0, return_index=True)
    if len(observed) == 0:
        return 0.0
    distance, _ = cKDTree(observed).query(truth[first], distance_upper_bound=np.hypot(tolerance, thickness / 2))
    return float(np.isfinite(distance).mean())


def training_pair(kind: str, split: str, index: int, view: int, multi: bool) -> tuple[np.ndarray, np.ndarray]:
    """The PCN's ``view``-th (partial, complete) pair of a shape, the same every call: the plate
    at a random pose, seen by 1 camera (or 2–4 merged with registration errors if ``multi``)
    from random directions 0.35–0.45 m away (320 × 240 pixels), each view with random ψ̄
    (60–75°) and disturbances; the partial (k × 3) and the complete cloud (2048 × 3) in the same world frame."""
    shape = _shape(kind, split, index)
    if int(view) != view or view < 0:
        raise ValueError(f"a view index is a whole number ≥ 0, got {view!r}")
    rng = np.random.default_rng((KINDS.index(kind), SPLITS.index(split), int(index), int(view), int(bool(multi)), 1))
    turn = Rotation.random(random_state=rng).as_matrix()
    pose = pin.SE3(turn, rng.uniform(-TRAINING_SHIFT, TRAINING_SHIFT, 3))
    placed = shape.transformed(pose)
    count = int(rng.integers(MULTI_VIEWS[0], MULTI_VIEWS[1] + 1)) if multi else 1
    views = [_training_view(placed, pose.translation, rng) for _ in range(count)]
    if multi:
        partial = merge_views(views, rng, rng.uniform(0.0, ROTATION_ERROR), rng.uniform(0.0, TRANSLATION_ERROR))
    else:
        partial = views[0]
    return partial, np.array(placed.ground_truth)


def _training_view(placed: Plate, centre: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One training capture: a camera from a random direction, drawn again while it shows the
    plate too little."""
    for _ in range(50):
        aim = centre + rng.uniform(-0.01, 0.01, 3)
        eye = aim + unit(rng.normal(size=3)) * rng.uniform(*TRAINING_DISTANCE)
        camera = Camera.from_fov(look_at(eye, aim, unit(rng.normal(size=3))), *TRAINING_RESOLUTION)
        psi = rng.uniform(*TRAINING_PSI)
        patches = rng.uniform(0.002, 0.005) if rng.random() < 0.5 else 0.0
        material = Material(
            psi,
            missing=rng.uniform(0.05, 0.2),
            patch_radius=patches,
            outliers=rng.uniform(0.0, 0.03),
            outlier_span=SHINY_METAL.outlier_span,
            noise=rng.uniform(0.0002, 0.0005),
        )
        points = partial_view(placed.mesh, camera, rng, material)
        if len(points) >= MIN_VIEW_POINTS:
            return points
    raise RuntimeError("no camera direction showed the plate in 50 draws")


@lru_cache(maxsize=32)
def _shape(kind: str, split: str, index: int) -> Plate:
    if kind not in KINDS:
        raise ValueError(f"unknown plate kind {kind!r} ({', '.join(KINDS)})")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} ({', '.join(SPLITS)})")
    if int(index) != index or index < 0:
        raise ValueError(f"a shape index is a whole number ≥ 0, got {index!r}")
    rng = np.random.default_rng((KINDS.index(kind), SPLITS.index(split), int(index)))
    return cfp(rng) if kind == "cfp" else clap(rng)


def _bent_centreline(rng: np.random.Generator, along: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """A CFP's centreline points at arc lengths ``along`` and their frames (n × 3 × 3, columns
    tangent, width direction, normal): a B-spline of ``degree`` through degree + 1 to degree + 4
    key points evenly along x, offset at random (edgewise a sixth as far), scaled to the length,
    drawn again until it bends no tighter than ``MIN_BEND_RADIUS``; twisted by a B-spline too."""
    length = along[-1]
    while True:
        count = degree + 1 + int(rng.integers(0, 4))
        reach = rng.uniform(*CFP_OFFSET)
        keys = np.column_stack([np.linspace(0.0, length, count), rng.uniform(-reach, reach, (count, 2)) * [1 / 6, 1]])
        knots = np.concatenate([np.zeros(degree), np.linspace(0.0, 1.0, count - degree + 1), np.ones(degree)])
        spline = BSpline(knots, keys, degree)
        u = np.linspace(0.0, 1.0, 20 * len(along))
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(spline(u), axis=0), axis=1))])
        scale = length / arc[-1]
        at = np.interp(along, arc * scale, u)
        centres, tangents = spline(at) * scale, spline.derivative()(at)
        tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
        turns = np.arccos(np.clip(np.einsum("ij,ij->i", tangents[1:], tangents[:-1]), -1.0, 1.0))
        if turns.max() <= (along[1] - along[0]) / MIN_BEND_RADIUS:
            break
    widths = np.empty_like(tangents)  # rotation-minimising: the width direction carried along by projection
    widths[0] = unit(np.array([0.0, 1.0, 0.0]) - tangents[0, 1] * tangents[0])
    for i in range(1, len(along)):
        widths[i] = unit(widths[i - 1] - (widths[i - 1] @ tangents[i]) * tangents[i])
    normals = np.cross(tangents, widths)
    twist_keys = rng.uniform(-1.0, 1.0, count) * rng.uniform(0.0, CFP_TWIST) / 2
    twist = BSpline(knots, twist_keys - twist_keys.mean(), degree)(along / length)[:, None]
    widths, normals = np.cos(twist) * widths + np.sin(twist) * normals, np.cos(twist) * normals - np.sin(twist) * widths
    return centres, np.stack([tangents, widths, normals], axis=2)


def _array_blank(centres: np.ndarray, radius: float, hole: float) -> tuple[np.ndarray, np.ndarray]:
    """The flat blank of overlapping discs of ``radius`` at x = ``centres`` (each with a hole of
    radius ``hole`` if > 0), triangulated: 2D points and CCW triangles. The outline and the holes
    are sampled every ``CLAP_EDGE`` and a triangular lattice fills the inside, kept clear of them,
    so the outline's segments are Delaunay edges: they cut the Delaunay triangulation into pieces,
    each inside or outside, and a piece is kept when most of its triangles' centroids are inside."""
    last = len(centres) - 1
    neck = np.arccos((centres[1] - centres[0]) / 2 / radius)  # where neighbouring circles cross
    upper = []
    for i, x in enumerate(centres):  # the upper arcs from the left tip to the right one, necks once
        start, stop = (np.pi if i == 0 else np.pi - neck), (0.0 if i == last else neck)
        angles = np.linspace(start, stop, max(2, int(np.ceil(radius * (start - stop) / CLAP_EDGE)) + 1))
        arc = np.column_stack([x + radius * np.cos(angles), radius * np.sin(angles)])
        upper.append(arc if i == last else arc[:-1])
    upper = np.vstack(upper)
    loops = [np.vstack([upper, upper[-2:0:-1] * [1.0, -1.0]])]
    if hole > 0:
        angles = np.linspace(0.0, 2 * np.pi, int(np.ceil(2 * np.pi * hole / CLAP_EDGE)), endpoint=False)
        loops += [np.column_stack([x + hole * np.cos(angles), hole * np.sin(angles)]) for x in centres]
    xs = np.arange(centres[0] - radius, centres[-1] + radius, CLAP_FILL)
    rows = np.arange(-radius, radius, CLAP_FILL * np.sqrt(3) / 2)
    lattice = np.vstack([np.column_stack([xs + j % 2 * CLAP_FILL / 2, 0 * xs + y]) for j, y in enumerate(rows)])
    away = _from_centres(lattice, centres)
    lattice = lattice[(away <= radius - 0.6 * CLAP_FILL) & (away >= hole + 0.6 * CLAP_FILL)]
    points = np.vstack(loops + [lattice])
    starts = np.cumsum([0] + [len(loop) for loop in loops])[:-1]
    segments = np.vstack(
        [
            start + np.column_stack([np.arange(len(loop)), np.roll(np.arange(len(loop)), -1)])
            for start, loop in zip(starts, loops, strict=True)
        ]
    )
    delaunay = Delaunay(points)
    triangles, neighbours = delaunay.simplices, delaunay.neighbors
    opposite = np.stack([triangles[:, [1, 2]], triangles[:, [2, 0]], triangles[:, [0, 1]]], axis=1).reshape(-1, 2)
    crossing = np.isin(np.sort(opposite, axis=1) @ [len(points), 1], np.sort(segments, axis=1) @ [len(points), 1])
    linked = (neighbours.ravel() >= 0) & ~crossing
    pairs = np.column_stack([np.repeat(np.arange(len(triangles)), 3), neighbours.ravel()])[linked]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(triangles),) * 2)
    _, piece = connected_components(graph, directed=False)
    nearest = _from_centres(points[triangles].mean(axis=1), centres)
    inside = (nearest <= radius) & (nearest >= hole)
    triangles = triangles[(np.bincount(piece, inside) > np.bincount(piece) / 2)[piece]]
    a, b, c = (points[triangles[:, i]] for i in range(3))
    clockwise = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0] < 0
    triangles[clockwise] = triangles[clockwise][:, ::-1]
    return points, triangles


def _from_centres(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Each 2D point's distance to the nearest of the centres (on the x axis)."""
    return np.sqrt(np.min((points[:, :1] - centres[None]) ** 2, axis=1) + points[:, 1] ** 2)


def _rbf_morph(rng: np.random.Generator, length: float):
    """A random thin-plate-spline morph of space about a blank along x: 3–6 control points on
    the x axis, each moved (within ``CLAP_MOVE``, mostly out of the plate's plane) and its
    neighbourhood turned (within ``CLAP_TURN``), pinned by handles 10 mm across and above it."""
    count = int(rng.integers(3, 7))
    controls = np.column_stack([np.linspace(-length / 2, length / 2, count), np.zeros((count, 2))])
    handles = 0.01 * np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    sources, targets = [], []
    for control in controls:
        move = rng.uniform(-1.0, 1.0, 3) * [0.0, CLAP_TURN[2] / CLAP_TURN[1], 1.0] * CLAP_MOVE
        move *= min(1.0, CLAP_MOVE / max(np.linalg.norm(move), 1e-12))
        turn = Rotation.from_euler("xyz", rng.uniform(-1.0, 1.0, 3) * CLAP_TURN).as_matrix()
        sources.append(control + handles)
        targets.append(control + move + handles @ turn.T)
    sources, targets = np.vstack(sources), np.vstack(targets)
    field = RBFInterpolator(sources, targets - sources, kernel="thin_plate_spline")
    return lambda points: points + field(points)


def _plate(
    kind: str,
    middle: np.ndarray,
    triangles: np.ndarray,
    thickness: float,
    rng: np.random.Generator,
    length: float,
    width: float,
) -> Plate:
    """The plate whose mid-surface is the blank's triangles (CCW in the blank) at ``middle``:
    the solid its faces offset ± h/2 along the mid-surface's normals and the boundary's walls,
    centred, the mid-surface Poisson-disk sampled."""
    n = len(middle)
    middle = middle - (middle.min(axis=0) + middle.max(axis=0)) / 2
    midsurface = open3d_mesh((middle, triangles)).compute_vertex_normals()
    offset = np.asarray(midsurface.vertex_normals) * thickness / 2
    edges = _edges(triangles, boundary=True)
    walls = np.vstack(
        [
            np.column_stack([edges[:, 0], edges[:, 0] + n, edges[:, 1]]),
            np.column_stack([edges[:, 1], edges[:, 0] + n, edges[:, 1] + n]),
        ]
    )
    mesh = open3d_mesh(
        (np.vstack([middle + offset, middle - offset]), np.vstack([triangles, triangles[:, ::-1] + n, walls]))
    ).compute_vertex_normals()
    o3d.utility.random.seed(int(rng.integers(2**31 - 1)))
    truth = np.asarray(midsurface.sample_points_poisson_disk(GROUND_TRUTH_POINTS).points)
    return Plate(kind, mesh, _frozen(truth), float(thickness), float(length), float(width), midsurface)


def _edges(triangles: np.ndarray, boundary: bool = False) -> np.ndarray:
    """A triangulation's edges (each once), or with ``boundary`` its boundary edges as their
    triangles run them (the interior on their left for CCW triangles)."""
    directed = np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    undirected, first, counts = np.unique(np.sort(directed, axis=1), axis=0, return_index=True, return_counts=True)
    return directed[first[counts == 1]] if boundary else undirected


def _points(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must be k × 3 points, got shape {points.shape}")
    return points


def _frozen(points: np.ndarray) -> np.ndarray:
    points = np.array(points, dtype=float)
    points.flags.writeable = False
    return points
