"""Registering point clouds: the rigid transform that lays a source cloud on a target, by ICP
(Open3D's ``registration_icp``), and the Open3D clouds it works on.

ICP only converges from within its correspondence distance of the answer, and is only precise
at a small one; so it runs coarse to fine, once per distance of a tuple, each pass from the last
one's transform. Point to point fits any shape; point to plane (the target's normals) lets a
surface slide along itself less than its points do, for plates and sheets. Each caller keeps its
own distances and criteria: a pass ends after ``max_iterations``, or once the fitness and the
RMSE change by less than ``tolerance`` (relative) from one iteration to the next.

Clouds are n × 3 arrays in metres; a transform is a 4 × 4 matrix (``target_T_source``), a
``pin.SE3`` by :func:`~shokunin.skills.geometry.transforms.pose_from_matrix`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shokunin import lazy

o3d = lazy.load("open3d")

REPEATABLE_DIGITS = 9
"""Decimals an ICP transform keeps where a run must repeat (a nanometre, a nanoradian): Open3D sums
its correspondences in parallel, so the same clouds give transforms that differ in their last bits
from call to call, and a scan that merges them would not repeat for a seed."""


def point_cloud(points: np.ndarray, voxel: float | None = None) -> o3d.geometry.PointCloud:
    """An Open3D cloud of ``points`` (n × 3, m), thinned to one point a ``voxel`` (m: the mean of
    the points in each) if given."""
    points = np.array(points, dtype=float).reshape(-1, 3)  # a copy: Open3D takes no read-only array
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return cloud.voxel_down_sample(voxel) if voxel else cloud


def thinned(points: np.ndarray, voxel: float) -> np.ndarray:
    """``points`` (n × 3, m) thinned to one a ``voxel`` (m), as :func:`point_cloud` thins them."""
    return np.asarray(point_cloud(points, voxel).points)


def with_normals(cloud: o3d.geometry.PointCloud, radius: float, neighbours: int = 30) -> o3d.geometry.PointCloud:
    """``cloud``, given normals: each point's across the plane of its neighbours within ``radius``
    (m), ``neighbours`` at most (for point-to-plane ICP, FPFH features)."""
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=neighbours))
    return cloud


def icp(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    distances: Sequence[float],
    initial: np.ndarray | None = None,
    point_to_plane: bool = False,
    max_iterations: int = 200,
    tolerance: float = 1e-9,
    digits: int | None = None,
) -> o3d.pipelines.registration.RegistrationResult:
    """ICP of ``source`` onto ``target`` from ``initial`` (4 × 4; the identity if None), one pass
    per correspondence distance of ``distances`` (m, coarse to fine), point to plane on the
    target's normals (:func:`with_normals`) or point to point. The last pass's result: its
    ``transformation`` (each pass's rounded to ``digits`` decimals if given, so that it repeats:
    :data:`REPEATABLE_DIGITS`), ``fitness`` (the share of source points matched) and
    ``inlier_rmse`` (m)."""
    registration = o3d.pipelines.registration
    if point_to_plane:
        estimation = registration.TransformationEstimationPointToPlane()
    else:
        estimation = registration.TransformationEstimationPointToPoint()
    criteria = registration.ICPConvergenceCriteria(
        relative_fitness=tolerance, relative_rmse=tolerance, max_iteration=max_iterations
    )
    transformation, result = np.eye(4) if initial is None else initial, None
    for distance in distances:
        result = registration.registration_icp(source, target, distance, transformation, estimation, criteria)
        transformation = result.transformation if digits is None else np.round(result.transformation, digits)
        result.transformation = transformation
    return result
