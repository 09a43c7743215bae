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

from shokunin.skills.geometry.meshes import Mesh, RobotMeshes, raycasting_scene
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan.plates import CAMERA_DISTANCE, PSI, Camera, look_at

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


@dataclass(frozen=True)
class Regions:
    """Key regions of S*: centres M, PCA normals, neighbour counts U, confidences C (eq. 4.2)."""

    centres: np.ndarray
    normals: np.ndarray
    counts: np.ndarray
    confidence: np.ndarray

    def complete(self, threshold: int) -> bool:
        """The termination rule (§4.5.3): every region has more than ``threshold`` neighbours."""
        return bool(self.counts.min() > threshold)


def align(completed: np.ndarray, observed: np.ndarray, max_distance: float = ICP_DISTANCE) -> np.ndarray:
    """S* moved onto S by point-to-point ICP (the network's output drifts by a few mm)."""
    source, target = _cloud(completed), _cloud(observed)
    found = o3d.pipelines.registration.registration_icp(
        source, target, max_distance, np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPoint()
    )
    return completed @ found.transformation[:3, :3].T + found.transformation[:3, 3]


def regions(observed: np.ndarray, completed: np.ndarray, voxel: float = KEY_VOXEL, radius: float = RADIUS) -> Regions:
    """Confidence of S*'s key regions from how densely S covers them (§4.5.1, eq. 4.2)."""
    if len(observed) == 0 or len(completed) == 0:
        raise ValueError(
            f"confidence needs points in both clouds (observed {len(observed)}, completed {len(completed)})"
        )
    completed_cloud = _cloud(completed)
    centres = np.asarray(completed_cloud.voxel_down_sample(voxel).points)
    tree = cKDTree(completed)
    near = tree.query(observed)[0] <= DENOISE_DISTANCE
    counts = (
        np.array([len(hits) for hits in cKDTree(observed[near]).query_ball_point(centres, radius)])
        if near.any()
        else np.zeros(len(centres), int)
    )
    confidence = (counts - counts.min()) / (counts.max() - counts.min() + 1)
    completed_cloud.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS, max_nn=NORMAL_NEIGHBOURS)
    )
    normals = np.asarray(completed_cloud.normals)[tree.query(centres)[1]]
    return Regions(centres, normals, counts, confidence)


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
    ``eye``) would add to the regions not yet confident."""
    low = found.confidence <= threshold
    if not low.any() or len(points) == 0:
        return 0.0
    sight = points - eye
    cosine = np.abs(np.einsum("ij,ij->i", sight, normals)) / np.maximum(
        np.linalg.norm(sight, axis=1) * np.linalg.norm(normals, axis=1), 1e-12
    )
    seen = np.arccos(np.clip(cosine, 0.0, 1.0)) <= psi
    near = cKDTree(points).query_ball_point(found.centres[low], radius)
    return float(
        sum((1.0 - confidence) * np.count_nonzero(seen[hits]) for hits, confidence in zip(near, found.confidence[low]))
    )


def reconstruct(points: np.ndarray) -> o3d.geometry.TriangleMesh:
    """Ω: a mesh over S* by ball pivoting (a thin plate has no inside for Poisson to fill)."""
    cloud = _cloud(points)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS, max_nn=NORMAL_NEIGHBOURS))
    spacing = float(np.mean(cloud.compute_nearest_neighbor_distance()))
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3.0 * spacing, 6.0 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(cloud, radii)
    mesh.compute_vertex_normals()
    return mesh


class PosedMeshes:
    """A target mesh and occluders, each fixed in its own frame, ray cast at any poses: the rays
    move into each mesh's frame instead of a scene being rebuilt, since the optimisers move the
    plate or the arm's links at every evaluation; and only the rays that hit the target are
    cast against the occluders."""

    def __init__(
        self, target: Mesh | o3d.geometry.TriangleMesh, occluders: list[Mesh | o3d.geometry.TriangleMesh] = ()
    ):
        self.scenes, self.spheres = [], []
        for mesh in (target, *occluders):
            vertices, triangles = _triangles(mesh) if isinstance(mesh, o3d.geometry.TriangleMesh) else mesh
            self.scenes.append(raycasting_scene([(vertices, triangles)]))
            centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
            self.spheres.append((centre, float(np.linalg.norm(vertices - centre, axis=1).max())))

    def target_hits(self, camera: Camera, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The camera's first hits on the target at ``poses[0]`` not hidden by an occluder at
        ``poses[k]`` (4 × 4, world): points and unit normals (world)."""
        rays = camera.rays()
        t, normals = self._cast(0, rays, poses[0])
        depth = t * (rays[:, 3:] @ camera.pose[:3, 2])
        hit = np.flatnonzero(np.isfinite(t) & (camera.near <= depth) & (depth <= camera.far))
        for index in range(1, len(self.scenes)):
            centre, radius = self.spheres[index]
            centre = poses[index][:3, :3] @ centre + poses[index][:3, 3]
            to_centre = centre - rays[hit, :3]
            along = np.einsum("ij,ij->i", to_centre, rays[hit, 3:])
            crossing = (np.einsum("ij,ij->i", to_centre, to_centre) - along**2 <= radius**2) & (along + radius > 0)
            if not crossing.any():
                continue  # no ray to the target passes near this occluder
            blocker, _ = self._cast(index, rays[hit[crossing]], poses[index])
            hidden = np.zeros(len(hit), dtype=bool)
            hidden[crossing] = blocker < t[hit[crossing]]
            hit = hit[~hidden]
        return rays[hit, :3] + t[hit, None] * rays[hit, 3:], normals[hit]

    def _cast(self, index: int, rays: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rotation, translation = pose[:3, :3], pose[:3, 3]
        local = np.empty((len(rays), 6), dtype=np.float32)
        local[:, :3], local[:, 3:] = (rays[:, :3] - translation) @ rotation, rays[:, 3:] @ rotation
        result = self.scenes[index].cast_rays(o3d.core.Tensor(local))
        normals = result["primitive_normals"].numpy().astype(np.float64) @ rotation.T
        return result["t_hit"].numpy().astype(np.float64), normals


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
    target = found.centres.mean(axis=0)
    scene = PosedMeshes(omega)
    coarse = _coarse(camera)

    def view(x: np.ndarray, like: Camera = camera) -> Camera:
        return _camera_like(like, x[:3], pin.exp3(x[3:]))

    def objective(x: np.ndarray) -> float:
        candidate = view(x, coarse)
        points, normals = scene.target_hits(candidate, [np.eye(4)])
        return -gain(found, points, normals, candidate.pose[:3, 3])

    constraints = [
        {"type": "ineq", "fun": lambda x: _in_image(view(x), found.centres)},
        {"type": "ineq", "fun": lambda x: np.linalg.norm(x[:3] - target) - VIEW_DISTANCE[0]},
        {"type": "ineq", "fun": lambda x: VIEW_DISTANCE[1] - np.linalg.norm(x[:3] - target)},
    ]
    starts = [_pose_vector(look_at(target + distance * d, target, _up(d))) for d in _directions(found)]
    x, value = _best_of(objective, starts, constraints, None)
    chosen = view(x)
    return Decision(chosen, None, -value)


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

    def occluders(self, q: np.ndarray) -> list[Mesh]:
        """The arm's link and gripper meshes placed at ``q`` (world frame)."""
        return self.links.at(q)

    def turned(self, q: np.ndarray, direction: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
        """The configuration turning the plate so that ``direction`` (plate frame) faces the
        camera, its point ``centre`` (plate frame) kept in place; None if IK finds none
        collision-free."""
        current = self.plate_pose(q)
        middle = current.act(centre)
        towards = self.camera.pose[:3, 3] - middle
        turn = pin.exp3(_rotation_between(current.rotation @ direction, towards / np.linalg.norm(towards)))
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
        links = [placement.homogeneous for placement in self.links.poses(q)]
        points, normals = self._scenes[1].target_hits(_coarse(self.camera), [pose.homogeneous, *links])
        inverse = pose.inverse()
        return (
            points @ inverse.rotation.T + inverse.translation,
            normals @ inverse.rotation.T,
            inverse.act(self.camera.pose[:3, 3]),
        )


def next_best_configuration(
    found: Regions, omega: o3d.geometry.TriangleMesh, held: HeldPlate, q: np.ndarray
) -> Decision:
    """Eq. 4.4: the joint angles, within their limits and collision-free, whose simulated capture
    of Ω (in the plate's frame, like ``found``) with the arm occluding it gains most; all of S*'s
    regions in the image and the plate within the scanner's range, as for NBV (else the arm
    brings a piece of the plate up to the lens, where the most points are)."""
    robot = held.robot
    centre = found.centres.mean(axis=0)
    lens = held.camera.pose[:3, 3]

    def regions_at(x: np.ndarray) -> np.ndarray:
        pose = held.plate_pose(x)
        return found.centres @ pose.rotation.T + pose.translation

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
    starts = [q] + _turned_configurations(held, found, q)
    x, value = _best_of(objective, starts, constraints, bounds)
    return Decision(held.camera, x, -value)


def _turned_configurations(held: HeldPlate, found: Regions, q: np.ndarray) -> list[np.ndarray]:
    """Candidate configurations: the plate turned so one low-confidence region's normal faces the
    camera (those IK reaches from ``q``)."""
    centre = found.centres.mean(axis=0)
    turned = (held.turned(q, normal, centre) for normal in _directions(found)[: 2 * STARTS])
    return [x for x in turned if x is not None]


def _best_of(
    objective: Callable[[np.ndarray], float], starts: list[np.ndarray], constraints, bounds
) -> tuple[np.ndarray, float]:
    """COBYLA from the best ``STARTS`` of ``starts`` (feasible ones first, then by their
    objective); the best feasible result, or the best start if none is feasible."""

    def feasible(x: np.ndarray) -> bool:
        return all(c["fun"](x) >= -1e-6 for c in constraints)

    scored = sorted((not feasible(x), objective(x), i) for i, x in enumerate(starts))
    infeasible, best, first = scored[0]
    best_x = starts[first]
    for _, _, index in scored[:STARTS]:
        found = minimize(
            objective,
            starts[index],
            method="COBYLA",
            constraints=constraints,
            bounds=bounds,
            options={"maxiter": MAX_ITERATIONS, "rhobeg": 0.1},
        )
        if feasible(found.x) and (infeasible or found.fun < best):
            best_x, best, infeasible = found.x, float(found.fun), False
    return np.asarray(best_x, dtype=float), best


def _directions(found: Regions) -> list[np.ndarray]:
    """View directions worth trying: each low-confidence region's normal both ways, least
    confident first, then an icosphere's."""
    order = np.argsort(found.confidence)
    low = [found.normals[i] for i in order if found.confidence[i] <= LOW_CONFIDENCE]
    sphere = np.asarray(o3d.geometry.TriangleMesh.create_icosahedron().subdivide_loop(CANDIDATES - 1).vertices)
    sphere = sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    return [d * sign for d in low for sign in (1.0, -1.0)] + list(sphere)


def _pose_vector(pose: np.ndarray) -> np.ndarray:
    return np.concatenate([pose[:3, 3], pin.log3(pose[:3, :3])])


def _coarse(camera: Camera) -> Camera:
    """The camera at ``DECISION_PIXELS``, for the optimisers' simulated captures."""
    return Camera(camera.pose, *DECISION_PIXELS, camera.fov, camera.near, camera.far)


def _camera_like(camera: Camera, position: np.ndarray, rotation: np.ndarray) -> Camera:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, position
    return Camera(pose, camera.width, camera.height, camera.fov, camera.near, camera.far)


def _in_image(camera: Camera, points: np.ndarray) -> float:
    """How far inside the image's edges the worst of ``points`` lies (the sine of an angle,
    roughly; below 0 when one is outside): a smooth constraint for COBYLA."""
    local = (points - camera.pose[:3, 3]) @ camera.pose[:3, :3]
    half_x = np.tan(camera.fov / 2)
    half_y = half_x * camera.height / camera.width
    margin = np.minimum(half_x * local[:, 2] - np.abs(local[:, 0]), half_y * local[:, 2] - np.abs(local[:, 1]))
    return float(np.min(margin / np.maximum(np.linalg.norm(local, axis=1), 1e-12)))


def _up(direction: np.ndarray) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation vector turning unit ``a`` onto unit ``b`` the short way."""
    axis = np.cross(a, b)
    sine, cosine = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if sine < 1e-9:
        if cosine > 0:
            return np.zeros(3)
        other = np.cross(a, _up(a))
        return np.pi * other / np.linalg.norm(other)
    return axis / sine * np.arctan2(sine, cosine)


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points, dtype=float)))


def _triangles(mesh: o3d.geometry.TriangleMesh) -> Mesh:
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)
