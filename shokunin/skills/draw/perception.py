"""Finding pens and surfaces in a depth cloud (thesis §3.5.1) and a held pen in the hand (§3.5.3).

The routine: remove the background (the table by a RANSAC plane, known fixtures and the robot
itself by their meshes), cluster what is left (DBSCAN), and register each model to its cluster: a
global search (RANSAC on FPFH features) refined by ICP (Open3D). The model's template is its
partial view from the camera, sampled *unevenly* by eq. 3.1, ρ = 1 / (1 + exp(π/2 − θ)) − 0.5,
θ the angle between a triangle's normal and the viewing ray: faces that face the camera get the
most points, side faces few, back faces none — the template looks like what the scanner returns.
``even=True`` gives the old routine (the visible faces sampled evenly) for comparison.

In-hand estimation crops the cloud around the gripper (its pose from FK), registers the pen from
where it should be, and corrects the in-hand pose by eq. 3.2.

Clouds are world-frame points, n × 3, in metres; poses are ``world_T_model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.meshes import Mesh, placed, raycasting_scene
from shokunin.skills.geometry.registration import icp, point_cloud, with_normals
from shokunin.skills.geometry.transforms import (
    in_frame,
    pose_from_matrix,
    rotation_between,
    triangle_corners,
    triangle_normals_and_areas,
)

o3d = lazy.load("open3d")
pin = lazy.load("pinocchio")


VOXEL = 0.002  # m: the template's and the global search's resolution
MIN_FITNESS = 0.5  # share of template points that must find the cloud for a registration to count


class PerceptionError(ValueError):
    """An object that cannot be found in a cloud, with the reason."""


@dataclass
class Registration:
    pose: pin.SE3  # world_T_model
    fitness: float  # share of template points within one voxel of the cloud
    rmse: float  # m, of those matches


def remove_background(
    points: np.ndarray,
    viewpoint: np.ndarray,
    known: list[Mesh] = (),
    distance: float = 0.003,
    workspace: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The points that are not background: off the dominant plane (the table, RANSAC) on the
    ``viewpoint``'s side of it, farther than ``distance`` from the ``known`` meshes (world: the
    tray, fixtures, the robot's links), and within ``workspace`` (world box: min, max) if given."""
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        raise PerceptionError(f"a cloud of {len(points)} points has no background to remove")
    o3d.utility.random.seed(0)
    (a, b, c, d), _ = point_cloud(points).segment_plane(distance, 3, 500)
    normal = np.array([a, b, c])
    if normal @ viewpoint + d < 0:
        normal, d = -normal, -d
    keep = points @ normal + d > distance
    if workspace is not None:
        keep &= np.all((points >= workspace[0]) & (points <= workspace[1]), axis=1)
    return without(points[keep], known, distance) if len(known) else points[keep]


def without(points: np.ndarray, meshes: list[Mesh], distance: float = 0.003) -> np.ndarray:
    """The points farther than ``distance`` from every mesh (world): a self filter when the meshes
    are the robot's links at its configuration, a fixture filter for a tray."""
    near = raycasting_scene(list(meshes)).compute_distance(o3d.core.Tensor(np.asarray(points, dtype=np.float32)))
    return points[near.numpy() >= distance]


def clusters(points: np.ndarray, eps: float = 0.005, min_points: int = 30) -> list[np.ndarray]:
    """DBSCAN clusters, largest first; noise dropped."""
    labels = np.asarray(point_cloud(points).cluster_dbscan(eps, min_points)) if len(points) else np.zeros(0, int)
    found = [points[labels == label] for label in range(labels.max() + 1)] if len(labels) else []
    return sorted(found, key=len, reverse=True)


def cluster_of(found: list[np.ndarray], mesh: Mesh, nominal: pin.SE3, what: str = "object") -> np.ndarray:
    """The cluster of a model expected at ``nominal``: the one whose centroid lies nearest the
    model's centre there, if within half the model's size of it."""
    low, high = mesh[0].min(axis=0), mesh[0].max(axis=0)
    centre, within = nominal.act((low + high) / 2), float(np.linalg.norm(high - low)) / 2
    if found:
        distances = [float(np.linalg.norm(cluster.mean(axis=0) - centre)) for cluster in found]
        best = int(np.argmin(distances))
        if distances[best] <= within:
            return found[best]
    raise PerceptionError(
        f"no cluster within {within * 1e3:.0f} mm of where the {what} should be "
        f"({', '.join(f'{v * 1e3:.0f}' for v in centre)} mm)"
    )


def view_template(
    mesh: Mesh,
    pose: pin.SE3,
    camera: np.ndarray,
    count: int = 8000,
    even: bool = False,
    seed: int = 0,
    occluders: list[Mesh] = (),
) -> np.ndarray:
    """The model's partial view from ``camera`` (world position), the model placed at ``pose``:
    points in the model frame, sampled by eq. 3.1 (or evenly over the visible faces), without
    those the model itself or the ``occluders`` (world meshes: the hand holding it) hide."""
    a, b, c = triangle_corners(mesh)
    normals, area = triangle_normals_and_areas(a, b, c)
    eye = pose.actInv(np.asarray(camera, dtype=float))  # the camera in the model frame
    view = (a + b + c) / 3 - eye
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    theta = np.arccos(np.clip(np.einsum("ij,ij->i", normals, view), -1.0, 1.0))  # π: facing the camera
    density = 1.0 / (1.0 + np.exp(np.pi / 2 - theta)) - 0.5  # eq. 3.1; ≤ 0 for back faces
    weights = np.where(density > 0, 1.0 if even else density, 0.0) * area
    rng = np.random.default_rng(seed)
    faces = rng.choice(len(area), size=count, p=weights / weights.sum())
    r1, r2 = rng.random(count), rng.random(count)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    points = a[faces] + r1[:, None] * (b[faces] - a[faces]) + r2[:, None] * (c[faces] - a[faces])
    blockers = [mesh] + [placed(occluder, pose.inverse()) for occluder in occluders]
    return points[~_hidden(blockers, points, eye)]


def _hidden(meshes: list[Mesh], points: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Whether each point is hidden from ``eye`` by the meshes (all in one frame)."""
    directions = points - eye
    distances = np.linalg.norm(directions, axis=1)
    rays = np.hstack([np.tile(eye, (len(points), 1)), directions / distances[:, None]]).astype(np.float32)
    hit = raycasting_scene(meshes).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return hit < distances - 1e-4


def register(
    template: np.ndarray,
    observed: np.ndarray,
    initial: pin.SE3 | None = None,
    voxel: float = VOXEL,
    seed: int = 0,
    global_search: bool = True,
    max_shift: float = np.inf,
) -> Registration:
    """The pose placing ``template`` (model frame) on ``observed`` (world): a global search (RANSAC
    on FPFH features of both, ``voxel``-sampled) and the ``initial`` guess, each refined by
    point-to-point ICP from coarse to fine (16 mm to 1 mm correspondences at 2 mm voxels) against
    the full cloud (a sampled target locks onto its own grid; point-to-plane slides along flat
    faces and pens), the best kept. A rival must beat
    the guess's fitness by 0.02 to win: on a symmetric model a near tie is the same pose; and it
    must lie within ``max_shift`` of the guess (an object does not jump: a far match is another
    object's, or a merged cluster's)."""
    registration = o3d.pipelines.registration
    source, target = point_cloud(template, voxel), point_cloud(observed)
    starts = [initial.homogeneous] if initial is not None else []
    if global_search:
        sampled = point_cloud(observed, voxel)
        for cloud in (source, sampled):
            with_normals(cloud, 3 * voxel)
        feature = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
        o3d.utility.random.seed(seed)
        quiet = o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error)
        with quiet:  # RANSAC's "too few correspondences" is not news
            coarse = registration.registration_ransac_based_on_feature_matching(
                source,
                sampled,
                registration.compute_fpfh_feature(source, feature),
                registration.compute_fpfh_feature(sampled, feature),
                True,
                1.5 * voxel,
                registration.TransformationEstimationPointToPoint(False),
                3,
                [
                    registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                    registration.CorrespondenceCheckerBasedOnDistance(1.5 * voxel),
                ],
                registration.RANSACConvergenceCriteria(100_000, 0.999),
            )
        starts.append(coarse.transformation)
    best = None
    for start in starts:
        refined = icp(source, target, (8 * voxel, 3 * voxel, voxel, voxel / 2), start, max_iterations=300)
        moved = (
            np.linalg.norm(np.asarray(refined.transformation)[:3, 3] - initial.translation)
            if initial is not None
            else 0.0
        )
        if best is None or (refined.fitness > best.fitness + 0.02 and moved <= max_shift):
            best = refined
    return Registration(pose_from_matrix(best.transformation), float(best.fitness), float(best.inlier_rmse))


def detect(
    mesh: Mesh,
    observed: np.ndarray,
    nominal: pin.SE3,
    camera: np.ndarray,
    even: bool = False,
    seed: int = 0,
    what: str = "object",
    occluders: list[Mesh] = (),
) -> Registration:
    """The pose of a model in its cluster: registered with the template seen from ``camera`` at
    its ``nominal`` pose (within a quarter of its size of it), then refined once more with the
    template seen at the found pose (what is visible moves with the object). Fails when too
    little of the template finds the cloud."""
    size = float(np.linalg.norm(mesh[0].max(axis=0) - mesh[0].min(axis=0)))
    voxel = min(VOXEL, size / 50)
    found = register(
        view_template(mesh, nominal, camera, even=even, seed=seed, occluders=occluders),
        observed,
        nominal,
        voxel,
        seed,
        max_shift=size / 4,
    )
    found = register(
        view_template(mesh, found.pose, camera, even=even, seed=seed + 1, occluders=occluders),
        observed,
        found.pose,
        voxel,
        seed,
        global_search=False,
    )
    if found.fitness < MIN_FITNESS:
        raise PerceptionError(
            f"the {what} does not match its cluster: {found.fitness:.0%} of its template within "
            f"{voxel * 1e3:.1f} mm (need {MIN_FITNESS:.0%})"
        )
    return found


def crop_around(points: np.ndarray, pose: pin.SE3, half_size: np.ndarray) -> np.ndarray:
    """The points inside a box of ``half_size`` (along its frame's axes) at ``pose``, e.g. around the gripper."""
    return points[np.all(np.abs(in_frame(points, pose)) <= half_size, axis=1)]


def in_hand_pose(
    mesh: Mesh,
    observed: np.ndarray,
    tcp: pin.SE3,
    expected: pin.SE3,
    camera: np.ndarray,
    seed: int = 0,
    hand: list[Mesh] = (),
) -> tuple[pin.SE3, Registration]:
    """The held pen's in-hand pose ``tcp_T_pen`` from the cloud around the hand (cropped and the
    robot itself filtered out: :func:`crop_around`, :func:`without`; ``hand``, the robot's
    meshes, hide part of the template as they hide part of the pen), the pen registered from
    where it should be (``tcp · expected``), corrected by eq. 3.2: the registration's correction
    Δ = world_T_real · world_T_sim⁻¹ applied to the expected pose, ``hand_T_real = tcp⁻¹ · Δ · tcp · hand_T_sim = tcp⁻¹ · world_T_real``.
    A pen is a body of revolution: its turn about its own axis is not seen (the registration
    leaves it anywhere within ~10°, which turns the hand as much about the pen when it draws), so
    the expected one is kept: the estimate is the tip and the axis found."""  # noqa: E501 (a table row)
    found = detect(mesh, observed, tcp * expected, camera, seed=seed, what="held pen", occluders=hand)
    seen = tcp.inverse() * found.pose
    turned = rotation_between(expected.rotation[:, 2], seen.rotation[:, 2]) @ expected.rotation
    return pin.SE3(turned, seen.translation), found
