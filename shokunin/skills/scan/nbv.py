"""Where to look next at a thin plate: confidence from a completed cloud, Algorithm 3's gain, and
the next best view (NBV, a 6-D camera pose) or next best configuration (NBC, the joints of the
arm holding the plate in front of a fixed scanner), by COBYLA (thesis §4.5, eqs. 4.2–4.4).

Confidence: the point completion network's output S* is aligned to the observation S by ICP;
S* is cut into key regions (one centre per 10 mm voxel); a region's confidence is how many of
S's points (those near S*, the rest are noise) lie within r of its centre, min–max normalised
(eq. 4.2); its normal comes from PCA over S*'s points within 15 mm.

Gain (Algorithm 3): a simulated capture of the mesh Ω reconstructed from S* (ray casting) counts,
for every region not yet confident (c ≤ 0.2), each captured point within r of its centre whose
normal (as a line) lies within ψ̄ of the line of sight, weighted 1 − c: looking at the regions
the network had to guess pays most.

NBV maximises the gain over the camera's position and rotation with the whole of S* in the
image and the camera within the scanner's range; NBC over the arm's joints within their limits,
the plate carried by the hand and the arm's own links occluding it (eq. 4.4f), the camera fixed,
under the same two constraints. Both start COBYLA from the best few of a
set of candidate views, as the objective is flat where no low-confidence region is in sight.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import pinocchio as pin
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.geometry.meshes import Mesh, RobotMeshes
from shokunin.skills.geometry.raycast import PosedMeshes
from shokunin.skills.geometry.registration import REPEATABLE_DIGITS, icp, point_cloud, thinned, with_normals
from shokunin.skills.geometry.transforms import pose_from_matrix, rotated, rotation_between, transformed, unit
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan.plates import CAMERA_DISTANCE, PSI

KEY_VOXEL = 0.01  # m: one key region per voxel of S*
RADIUS = 0.01  # m: r, neighbours counted around a region's centre
LOW_CONFIDENCE = 0.2  # regions at or below this count in the gain
NORMAL_RADIUS = 0.015  # m, and at most NORMAL_NEIGHBOURS points, for a region's PCA normal
NORMAL_NEIGHBOURS = 200
ICP_DISTANCE = 0.02  # m: the largest correspondence when aligning S* to S
DENOISE_DISTANCE = 0.005  # m: observed points farther than this from S* are noise, not counted
VIEW_DISTANCE = (0.25, 0.6)  # m: the scanner's working range
STARTS = 2  # COBYLA runs from the best this many candidate views
DECISION_PIXELS = (100, 75)  # a simulated capture's resolution (enough to count points per 10 mm region)
MAX_ITERATIONS = 50  # COBYLA iterations per run
CANDIDATES = 2  # icosphere subdivision for candidate view directions (42 at 2)
IN_SIGHT = 0.5  # a handover shows at least this share of what the camera would see of the plate without the arm


@dataclass(frozen=True)
class Regions:
    """Key regions of S*: centres M, PCA normals, neighbour counts U, confidences C (eq. 4.2).
    ``sided``: the regions of a solid part's faces (:func:`regions` with ``seen_from``)."""

    centres: np.ndarray
    normals: np.ndarray
    counts: np.ndarray
    confidence: np.ndarray
    sided: bool = False

    def complete(self, threshold: int) -> bool:
        """The termination rule (§4.5.3): every region has more than ``threshold`` neighbours."""
        return bool(self.counts.min() > threshold)

    def __getitem__(self, kept) -> Regions:
        return Regions(self.centres[kept], self.normals[kept], self.counts[kept], self.confidence[kept], self.sided)


def align(completed: np.ndarray, observed: np.ndarray, max_distance: float = ICP_DISTANCE) -> np.ndarray:
    """S* moved onto S by point-to-point ICP from where it is, one pass at ``max_distance`` within
    Open3D's default criteria (30 iterations, 1e-6): the network's output drifts by a few mm."""
    source, target = point_cloud(completed), point_cloud(observed)
    found = icp(source, target, (max_distance,), max_iterations=30, tolerance=1e-6, digits=REPEATABLE_DIGITS)
    return transformed(completed, pose_from_matrix(found.transformation))


def regions(
    observed: np.ndarray,
    completed: np.ndarray,
    voxel: float = KEY_VOXEL,
    radius: float = RADIUS,
    seen_from: np.ndarray | None = None,
) -> Regions:
    """Confidence of S*'s key regions from how densely S covers them (§4.5.1, eq. 4.2). With
    ``seen_from`` (each observed point's direction to the camera that saw it) the part is a solid
    whose two faces both count, even where they lie 2 mm apart (a sheet): each region is two, one
    a face, its normal out of that face, counting the points seen from its side; else (the
    thesis's thin plates, their truth the mid-surface) one face seen is the region seen."""
    if len(observed) == 0 or len(completed) == 0:
        raise ValueError(
            f"confidence needs points in both clouds (observed {len(observed)}, completed {len(completed)})"
        )
    centres = thinned(completed, voxel)
    tree = cKDTree(completed)
    normals = np.asarray(with_normals(point_cloud(completed), NORMAL_RADIUS, NORMAL_NEIGHBOURS).normals)
    normals = normals[tree.query(centres)[1]]
    near = tree.query(observed)[0] <= DENOISE_DISTANCE
    hits = cKDTree(observed[near]).query_ball_point(centres, radius) if near.any() else [[] for _ in centres]
    if seen_from is None:
        counts = np.array([len(found) for found in hits])
    else:
        sides = seen_from[near]
        counts = np.array(
            [[np.count_nonzero(sides[found] @ (sign * n) > 0) for found, n in zip(hits, normals)] for sign in (1, -1)]
        ).ravel()
        centres, normals = np.vstack([centres, centres]), np.vstack([normals, -normals])
    confidence = (counts - counts.min()) / (counts.max() - counts.min() + 1)
    return Regions(centres, normals, counts, confidence, seen_from is not None)


def gain(
    found: Regions,
    points: np.ndarray,
    normals: np.ndarray,
    eye: np.ndarray,
    threshold: float = LOW_CONFIDENCE,
    radius: float = RADIUS,
    psi: float = PSI,
) -> float:
    """Algorithm 3: the confidence a capture (``points`` with their surface ``normals``, seen from
    ``eye``) would add to the regions not yet confident; a sided region (a solid's face) gains
    only the points seen from its side."""
    low = found.confidence <= threshold
    if not low.any() or len(points) == 0:
        return 0.0
    sight = points - eye
    cosine = np.abs(np.einsum("ij,ij->i", sight, normals)) / np.maximum(
        np.linalg.norm(sight, axis=1) * np.linalg.norm(normals, axis=1), 1e-12
    )
    seen = np.arccos(np.clip(cosine, 0.0, 1.0)) <= psi
    near = cKDTree(points).query_ball_point(found.centres[low], radius)
    total = 0.0
    for hits, confidence, normal in zip(near, found.confidence[low], found.normals[low]):
        counted = seen[hits] & (sight[hits] @ normal < 0) if found.sided else seen[hits]
        total += (1.0 - confidence) * np.count_nonzero(counted)
    return float(total)


def reconstruct(points: np.ndarray) -> o3d.geometry.TriangleMesh:
    """Ω: a mesh over S* by ball pivoting (a thin plate has no inside for Poisson to fill)."""
    cloud = with_normals(point_cloud(points), NORMAL_RADIUS, NORMAL_NEIGHBOURS)
    spacing = float(np.mean(cloud.compute_nearest_neighbor_distance()))
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3.0 * spacing, 6.0 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(cloud, radii)
    mesh.compute_vertex_normals()
    return mesh


@dataclass(frozen=True)
class Decision:
    """What the optimiser chose: a camera pose (NBV) or joint angles (NBC), and its gain."""

    camera: Camera
    q: np.ndarray | None
    gain: float


def next_best_view(
    found: Regions, omega: o3d.geometry.TriangleMesh, camera: Camera, distance: float = CAMERA_DISTANCE
) -> Decision:
    """Eq. 4.3: the camera pose (x, y, z and a rotation vector) whose simulated capture of Ω gains
    most, all of S*'s regions in the image (the gain, a count of points, grows as the camera
    nears, so with only S*'s centre in view the optimum crops the plate) and the camera within
    the scanner's range."""
    return ranked_views(found, omega, camera, distance)[0]


def ranked_views(
    found: Regions,
    omega: o3d.geometry.TriangleMesh,
    camera: Camera,
    distance: float = CAMERA_DISTANCE,
    cancelled: Callable[[], bool] | None = None,
) -> list[Decision]:
    """:func:`next_best_view`'s candidates, best first (as :func:`ranked_configurations`, and
    none once ``cancelled()``)."""
    target = found.centres.mean(axis=0)
    scene = PosedMeshes(omega)
    coarse = _coarse(camera)

    def view(x: np.ndarray, like: Camera = camera) -> Camera:
        return like.at(pin.SE3(pin.exp3(x[3:]), x[:3]))

    def objective(x: np.ndarray) -> float:
        candidate = view(x, coarse)
        points, normals = scene.target_hits(candidate, [pin.SE3.Identity()])
        return -gain(found, points, normals, candidate.pose.translation)

    constraints = [
        {"type": "ineq", "fun": lambda x: _in_image(view(x), found.centres)},
        {"type": "ineq", "fun": lambda x: np.linalg.norm(x[:3] - target) - VIEW_DISTANCE[0]},
        {"type": "ineq", "fun": lambda x: VIEW_DISTANCE[1] - np.linalg.norm(x[:3] - target)},
    ]
    starts = [_pose_vector(look_at(target + distance * d, target, _up(d))) for d in _directions(found)]
    ranked = _ranked(objective, starts, constraints, None, cancelled)
    return [Decision(view(x), None, -value) for x, value in ranked]


class HeldPlate:
    """The NBC set-up: the arm holds the plate (``hand_T_plate``) in front of a fixed camera; the
    arm's links (and the gripper) occlude the plate in the camera's view."""

    def __init__(self, robot: Robot, camera: Camera, hand_T_plate: pin.SE3, world: CollisionWorld | None = None):
        self.robot, self.camera, self.hand_T_plate = robot, camera, hand_T_plate
        self.world = world if world is not None else CollisionWorld(robot)
        self.links = RobotMeshes(robot)
        self._scenes: tuple[o3d.geometry.TriangleMesh, PosedMeshes] | None = None

    def plate_pose(self, q: np.ndarray) -> pin.SE3:
        return self.robot.fk(q) * self.hand_T_plate

    def handed_over(
        self, centre: np.ndarray, at: np.ndarray, rng: np.random.Generator, mesh: Mesh | None = None
    ) -> np.ndarray:
        """A configuration holding the plate's point ``centre`` (plate frame) at ``at`` (world) at
        a random turn, as a person hands it over: collision-free, ``at`` in the camera's view and,
        given the plate's ``mesh`` (plate frame), the arm hiding at most half of what the camera
        would see of it (a part hanging below the hand, the arm over it, shows nothing: the tree
        would capture the same empty view again and again)."""
        for _ in range(50):
            turn = pin.exp3(unit(rng.normal(size=3)) * rng.uniform(0.0, np.pi))
            plate = pin.SE3(turn, at - turn @ centre)
            ik = solve_ik(self.robot, plate * self.hand_T_plate.inverse(), self.robot.home, world=self.world, rng=rng)
            if ik.success and self.camera.sees(plate.act(centre)[None])[0] and self.in_sight(ik.q, mesh):
                return ik.q
        raise RuntimeError("no configuration found that holds the plate in the camera's view")

    def in_sight(self, q: np.ndarray, mesh: Mesh | None) -> bool:
        """Whether the arm at ``q`` hides at most half of the camera's hits on the plate's
        ``mesh`` (plate frame; True without one)."""
        if mesh is None:
            return True
        seen = len(self.capture(q, mesh)[0])
        bare = len(PosedMeshes(mesh).target_hits(_coarse(self.camera), [self.plate_pose(q)])[0])
        return bare > 0 and seen >= IN_SIGHT * bare

    def occluders(self, q: np.ndarray) -> list[Mesh]:
        """The arm's link and gripper meshes placed at ``q`` (world frame)."""
        return self.links.at(q)

    def turned(self, q: np.ndarray, direction: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
        """The configuration turning the plate so that ``direction`` (plate frame) faces the
        camera, its point ``centre`` (plate frame) kept in place; None if IK finds none
        collision-free."""
        current = self.plate_pose(q)
        middle = current.act(centre)
        turn = rotation_between(current.rotation @ direction, unit(self.camera.pose.translation - middle))
        rotation = turn @ current.rotation
        plate = pin.SE3(rotation, middle - rotation @ centre)
        ik = solve_ik(
            self.robot,
            plate * self.hand_T_plate.inverse(),
            q,
            world=self.world,
            options=IKOptions(restarts=4),
            rng=np.random.default_rng(0),
        )  # restarts drawn the same each time: a decision repeats
        return ik.q if ik.success else None

    def capture(self, q: np.ndarray, plate_mesh: o3d.geometry.TriangleMesh):
        """The camera's first hits on the plate (mesh in the plate's frame) at ``q``, with the arm
        in the way, at the optimisers' coarse resolution: points and normals in the plate's
        frame, and the camera's position there."""
        if self._scenes is None or self._scenes[0] is not plate_mesh:
            self._scenes = (plate_mesh, PosedMeshes(plate_mesh, self.links.meshes))
        pose = self.plate_pose(q)
        points, normals = self._scenes[1].target_hits(_coarse(self.camera), [pose, *self.links.poses(q)])
        inverse = pose.inverse()
        return (
            transformed(points, inverse),
            rotated(normals, inverse.rotation),
            inverse.act(self.camera.pose.translation),
        )


def next_best_configuration(
    found: Regions, omega: o3d.geometry.TriangleMesh, held: HeldPlate, q: np.ndarray
) -> Decision:
    """Eq. 4.4: the joint angles, within their limits and collision-free, whose simulated capture
    of Ω (in the plate's frame, like ``found``) with the arm occluding it gains most; all of S*'s
    regions in the image and the plate within the scanner's range, as for NBV (else the arm
    brings a piece of the plate up to the lens, where the most points are)."""
    return ranked_configurations(found, omega, held, q)[0]


def ranked_configurations(
    found: Regions,
    omega: o3d.geometry.TriangleMesh,
    held: HeldPlate,
    q: np.ndarray,
    cancelled: Callable[[], bool] | None = None,
) -> list[Decision]:
    """:func:`next_best_configuration`'s candidates, best first: COBYLA's results and the
    configurations it started from, the feasible ones by their gain, then the others (a
    decision whose motion fails falls back on the next; the first is the next best). None once
    ``cancelled()`` (a halt), which is asked before each IK of a start and each evaluation of
    the gain."""
    robot = held.robot
    centre = found.centres.mean(axis=0)
    lens = held.camera.pose.translation

    def regions_at(x: np.ndarray) -> np.ndarray:
        return transformed(found.centres, held.plate_pose(x))

    def objective(x: np.ndarray) -> float:
        if not robot.within_limits(x) or held.world.in_collision(x):
            return 0.0
        points, normals, eye = held.capture(x, omega)
        return -gain(found, points, normals, eye)

    constraints = [
        {"type": "ineq", "fun": lambda x: _in_image(held.camera, regions_at(x))},
        {"type": "ineq", "fun": lambda x: np.linalg.norm(held.plate_pose(x).act(centre) - lens) - VIEW_DISTANCE[0]},
        {"type": "ineq", "fun": lambda x: VIEW_DISTANCE[1] - np.linalg.norm(held.plate_pose(x).act(centre) - lens)},
    ]
    bounds = list(zip(robot.lower, robot.upper))
    stopped = cancelled if cancelled is not None else lambda: False
    starts = [q] + _turned_configurations(held, found, q, stopped)
    ranked = _ranked(objective, starts, constraints, bounds, stopped)
    return [Decision(held.camera, x, -value) for x, value in ranked]


def _turned_configurations(
    held: HeldPlate, found: Regions, q: np.ndarray, cancelled: Callable[[], bool]
) -> list[np.ndarray]:
    """Candidate configurations: the plate turned so one low-confidence region's normal faces the
    camera (those IK reaches from ``q``; those turned before ``cancelled()``)."""
    centre = found.centres.mean(axis=0)
    turned = (held.turned(q, normal, centre) for normal in _directions(found)[: 2 * STARTS] if not cancelled())
    return [x for x in turned if x is not None]


def _best_of(
    objective: Callable[[np.ndarray], float], starts: list[np.ndarray], constraints, bounds
) -> tuple[np.ndarray, float]:
    """The best of :func:`_ranked`."""
    return _ranked(objective, starts, constraints, bounds)[0]


class _Cancelled(Exception):
    """Raised by the objective once ``cancelled()``: it breaks off SciPy's COBYLA."""


def _ranked(
    objective: Callable[[np.ndarray], float],
    starts: list[np.ndarray],
    constraints,
    bounds,
    cancelled: Callable[[], bool] | None = None,
) -> list[tuple[np.ndarray, float]]:
    """COBYLA from the best ``STARTS`` of ``starts`` (feasible ones first, then by their
    objective); the starts and the feasible results, feasible ones first, each by its objective
    (a start before a result as good). None once ``cancelled()``, asked before each evaluation
    of the objective (a few ms of ray casting each; COBYLA takes no cancel of its own)."""

    def feasible(x: np.ndarray) -> bool:
        return all(c["fun"](x) >= -1e-6 for c in constraints)

    def asked(x: np.ndarray) -> float:
        if cancelled is not None and cancelled():
            raise _Cancelled
        return objective(x)

    try:
        scored = sorted((not feasible(x), asked(x), i) for i, x in enumerate(starts))
        found = [(infeasible, value, np.asarray(starts[i], dtype=float)) for infeasible, value, i in scored]
        for _, _, index in scored[:STARTS]:
            result = minimize(
                asked,
                starts[index],
                method="COBYLA",
                constraints=constraints,
                bounds=bounds,
                options={"maxiter": MAX_ITERATIONS, "rhobeg": 0.1},
            )
            if feasible(result.x):
                found.append((False, float(result.fun), np.asarray(result.x, dtype=float)))
    except _Cancelled:
        return []
    order = sorted(range(len(found)), key=lambda k: (found[k][0], found[k][1], k))
    return [(found[k][2], found[k][1]) for k in order]


def _directions(found: Regions) -> list[np.ndarray]:
    """View directions worth trying: each low-confidence region's normal both ways, least
    confident first, then an icosphere's."""
    order = np.argsort(found.confidence)
    low = [found.normals[i] for i in order if found.confidence[i] <= LOW_CONFIDENCE]
    sphere = np.asarray(o3d.geometry.TriangleMesh.create_icosahedron().subdivide_loop(CANDIDATES - 1).vertices)
    sphere = sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    return [d * sign for d in low for sign in (1.0, -1.0)] + list(sphere)


def _pose_vector(pose: pin.SE3) -> np.ndarray:
    return np.concatenate([pose.translation, pin.log3(pose.rotation)])


def _coarse(camera: Camera) -> Camera:
    """The camera at ``DECISION_PIXELS``, for the optimisers' simulated captures."""
    return camera.resized(*DECISION_PIXELS)


def _in_image(camera: Camera, points: np.ndarray) -> float:
    """How far inside the image's edges the worst of ``points`` lies (the sine of an angle,
    roughly; below 0 when one is outside): a smooth constraint for COBYLA."""
    return float(np.min(camera.image_margins(points)))


def _up(direction: np.ndarray) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
