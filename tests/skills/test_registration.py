"""Registration: coarse-to-fine ICP recovers a known rigid displacement of a sampled surface, point
to point and point to plane; 4 × 4 matrices and poses convert both ways."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.geometry.registration import REPEATABLE_DIGITS, icp, point_cloud, thinned, with_normals
from shokunin.skills.geometry.transforms import in_frame, pose_from_matrix

TURN = pin.utils.rotate("z", np.radians(4.0)) @ pin.utils.rotate("x", np.radians(2.0))
TRUE = pin.SE3(TURN, np.r_[0.003, -0.002, 0.001])  # the source's displacement: 4° and 3 mm


def surface(count: int, seed: int) -> np.ndarray:
    """Points on a curved 10 × 10 cm patch (m): bumps in x and y, so no shift or turn slides it
    onto itself."""
    xy = np.random.default_rng(seed).uniform(-0.05, 0.05, (count, 2))
    z = 0.01 * np.sin(40 * xy[:, 0]) + 0.008 * np.cos(30 * xy[:, 1]) + 5 * xy[:, 0] * xy[:, 1]
    return np.column_stack([xy, z])


@pytest.mark.parametrize("point_to_plane", [False, True])
def test_icp_recovers_a_known_rigid_transform_of_a_sampled_surface(point_to_plane):
    points = surface(20_000, seed=0)
    target = point_cloud(points)
    if point_to_plane:
        with_normals(target, 0.005)
    source = point_cloud(in_frame(points[::4], TRUE))  # a quarter of the samples, displaced
    result = icp(source, target, (0.02, 0.01, 0.004, 0.002), point_to_plane=point_to_plane)
    found = pose_from_matrix(result.transformation)
    assert np.linalg.norm(found.translation - TRUE.translation) < 1e-9
    assert np.linalg.norm(pin.log3(found.rotation.T @ TRUE.rotation)) < 1e-9  # rad
    assert result.fitness == 1.0 and result.inlier_rmse < 1e-9


def test_icp_starts_from_the_initial_transform():
    points = surface(20_000, seed=0)
    source, target = point_cloud(in_frame(points[::4], TRUE)), point_cloud(points)
    fine = (0.0005,)
    lost = icp(source, target, fine).transformation  # from the identity: too far for a fine pass alone
    assert np.linalg.norm(lost[:3, 3] - TRUE.translation) > 1e-3
    result = icp(source, target, fine, initial=TRUE.homogeneous)  # from the answer: it stays
    assert result.fitness == 1.0 and np.allclose(result.transformation, TRUE.homogeneous, atol=1e-9)


def test_a_matrix_and_a_pose_round_trip():
    pose = pin.SE3.Random()
    back = pose_from_matrix(pose.homogeneous)
    assert np.array_equal(back.rotation, pose.rotation) and np.array_equal(back.translation, pose.translation)
    matrix = TRUE.homogeneous
    assert np.array_equal(pose_from_matrix(matrix).homogeneous, matrix)


def test_clouds_come_from_points_thinned_to_a_voxel():
    points = surface(20_000, seed=2)
    assert np.array_equal(np.asarray(point_cloud(points).points), points)
    assert len(point_cloud(np.zeros(0)).points) == 0
    sparse = thinned(points, 0.005)
    assert 300 < len(sparse) < 2_000 and np.allclose(sparse, np.asarray(point_cloud(points, 0.005).points))


def test_icp_rounded_repeats_its_transform_on_the_same_clouds():
    """Open3D sums in parallel, so its raw transforms differ in their last bits from call to call
    (5 calls, 5 transforms, here): a scan that merges them would not repeat for a seed; rounded to
    REPEATABLE_DIGITS they are the same."""
    points = surface(20_000, seed=0)
    noise = np.random.default_rng(1).normal(0.0, 3e-4, points.shape)  # 0.3 mm, as a capture's
    view = in_frame(points[1::3], pin.SE3(pin.utils.rotate("z", 0.02), np.r_[0.002, 0.0, 0.0])) + noise[1::3]
    target = with_normals(point_cloud(points[::3] + noise[::3]), 0.005)

    def fitted() -> bytes:
        fit = icp(point_cloud(view), target, (0.02, 0.01, 0.004), point_to_plane=True, digits=REPEATABLE_DIGITS)
        return fit.transformation.tobytes()

    assert len({fitted() for _ in range(5)}) == 1
