"""A scan's views, checked and registered (thesis §4.6.2): the plate's points of a capture, how far
they spread off their surface, and how well a view registered by the arm's kinematics fits the
merged cloud, as it is and after ICP.

Clouds are n × 3 arrays in metres; a view and the cloud are in the same frame (the plate's).
Open3D and SciPy load on first use (:mod:`shokunin.lazy`).
"""

from __future__ import annotations

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.meshes import Mesh
from shokunin.skills.geometry.registration import REPEATABLE_DIGITS, icp, point_cloud, thinned, with_normals
from shokunin.skills.geometry.transforms import pose_from_matrix, transformed

pin = lazy.load("pinocchio")
o3d = lazy.load("open3d")

FINAL_VOXEL = 0.001  # m: the merged cloud is thinned to this before its mesh is built
ICP_DISTANCES = (0.03, 0.01, 0.004)  # m: coarse to fine correspondence distances, registering a view on the cloud
CLUSTER_EPS, CLUSTER_POINTS = 0.005, 10  # m, points: DBSCAN of the plate's points
MIN_CLUSTER = 30  # points: a smaller cluster is stray points, not the plate
NORMAL_RADIUS = 0.005  # m: the merged cloud's normals, for point-to-plane ICP
FIT_DISTANCE = 0.004  # m: a view's point this close to the merged cloud fits it (beyond a plate's thickness)
SPREAD_RADIUS, SPREAD_NEIGHBOURS = 0.005, 100  # m, points: a point's neighbours (all within 5 mm), for its spread


def plate_points(points: np.ndarray, centre: np.ndarray, reach: float, others: list[Mesh], voxel: float) -> np.ndarray:
    """The plate's points of a capture (world): those within ``reach`` of ``centre`` (the hand, or
    the plate's place), off the ``others`` meshes (the fixed objects, the robot's links: a self
    filter), thinned to ``voxel``, in clusters (DBSCAN, 5 mm) of MIN_CLUSTER points or more: stray
    points are no plate; an object before the plate within ``reach`` is kept with it."""
    from shokunin.skills.draw.perception import clusters, without

    near = points[np.linalg.norm(points - centre, axis=1) <= reach]
    kept = without(near, others) if len(near) else near
    if len(kept):
        kept = thinned(kept, voxel)
        parts = [part for part in clusters(kept, CLUSTER_EPS, CLUSTER_POINTS) if len(part) >= MIN_CLUSTER]
        kept = np.vstack(parts) if parts else np.zeros((0, 3))
    return kept


def surface_spread(points: np.ndarray) -> float:
    """How far a view's points spread off the surface they sample (m): the median, over the
    points, of the RMS distance of their neighbours (those within 5 mm) from those
    neighbours' plane. The simulated camera's views of a sheet (0.2 mm of noise) spread 0.2–0.65
    mm, their bends and edges included; a capture with 2 mm of noise 1.1 mm, with 5 mm 1.35 (the
    1 mm voxels bound it)."""
    cloud = point_cloud(points)
    cloud.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(radius=SPREAD_RADIUS, max_nn=SPREAD_NEIGHBOURS))
    least = np.linalg.eigvalsh(np.asarray(cloud.covariances))[:, 0]  # the variance across the local plane
    return float(np.median(np.sqrt(np.clip(least, 0.0, None))))


def registration_check(points: np.ndarray, cloud: np.ndarray) -> tuple[pin.SE3, float, float]:
    """How well a view registered by the arm's kinematics (``points``, plate frame) fits the
    merged ``cloud``, and how well it would after ICP: the correction, and the share of the view's
    points within FIT_DISTANCE of the cloud before and after it."""
    from scipy.spatial import cKDTree

    correction = icp_correction(points, cloud)
    tree = cKDTree(cloud)
    before = float(np.mean(tree.query(points)[0] <= FIT_DISTANCE))
    after = float(np.mean(tree.query(transformed(points, correction))[0] <= FIT_DISTANCE))
    return correction, before, after


def icp_correction(points: np.ndarray, cloud: np.ndarray) -> pin.SE3:
    """ICP of ``points`` onto ``cloud`` from where they are, coarse to fine, point to plane (a
    plate's surface slides along itself less than its points do), within Open3D's default
    criteria (30 iterations, 1e-6), rounded so that a scan that merges it repeats."""
    target = with_normals(point_cloud(cloud), NORMAL_RADIUS)
    criteria = {"max_iterations": 30, "tolerance": 1e-6, "digits": REPEATABLE_DIGITS}
    fit = icp(point_cloud(points), target, ICP_DISTANCES, point_to_plane=True, **criteria)
    return pose_from_matrix(fit.transformation)
