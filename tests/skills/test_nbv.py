"""Confidence, Algorithm 3's gain, NBV and NBC (thesis §4.5) and the scanning loop."""

import numpy as np
import open3d as o3d
import pinocchio as pin
import pytest

from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.scan import nbv, plates, scanning


def square(size: float = 0.04, step: float = 0.001, z: float = 0.0) -> np.ndarray:
    xs = np.arange(-size / 2, size / 2 + 1e-9, step)
    x, y = np.meshgrid(xs, xs)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


def test_regions_seen_densely_are_confident_and_unseen_ones_are_not_with_the_plane_normal():
    completed = square()
    observed = completed[completed[:, 0] < -0.005]  # the left part seen, the right never
    found = nbv.regions(observed, completed)
    left, right = found.centres[:, 0] < -0.015, found.centres[:, 0] > 0.005
    assert left.any() and right.any()
    assert np.all(found.counts[right] == 0) and np.all(found.confidence[right] == 0.0)
    # eq. 4.2: the best-covered region has u_max / (u_max - u_min + 1), just under 1
    assert found.confidence.max() == pytest.approx(found.counts.max() / (found.counts.max() - found.counts.min() + 1))
    assert np.all(found.confidence[left] > 0.5)
    assert np.allclose(np.abs(found.normals[:, 2]), 1.0, atol=1e-6)
    assert not found.complete(threshold=0) and nbv.regions(completed, completed).complete(threshold=10)


def test_noise_far_from_the_completed_cloud_does_not_count_as_coverage():
    completed = square()
    noise = completed[completed[:, 0] > 0.005] + [0.0, 0.0, 0.02]  # 20 mm above the unseen part
    found = nbv.regions(np.vstack([completed[completed[:, 0] < -0.005], noise]), completed)
    assert np.all(found.counts[found.centres[:, 0] > 0.005] == 0)


def test_the_gain_sums_one_minus_confidence_over_points_seen_within_psi_near_unconfident_regions():
    centres = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    found = nbv.Regions(centres, np.tile([0.0, 0.0, 1.0], (3, 1)), np.array([0, 5, 10]), np.array([0.0, 0.5, 0.9]))
    eye = np.array([0.0, 0.0, 0.4])
    facing = np.array([[0.001, 0.0, 0.0], [-0.002, 0.001, 0.0], [0.0, 0.003, 0.0]])
    points = np.vstack([facing, [[0.1, 0.001, 0.0]], [[0.004, 0.0, 0.0]]])  # + one near a confident region, one grazing
    normals = np.vstack(
        [np.tile([0.0, 0.0, -1.0], (3, 1)), [[0.0, 0.0, 1.0]], [[0.0, 1.0, 0.0]]]
    )  # a normal is a line: -z counts
    assert nbv.gain(found, points, normals, eye) == pytest.approx(3.0)
    found_half = nbv.Regions(centres, found.normals, found.counts, np.array([0.1, 0.5, 0.9]))
    assert nbv.gain(found_half, points, normals, eye) == pytest.approx(3 * 0.9)


def test_an_occluder_between_the_camera_and_the_target_hides_it():
    target = o3d.geometry.TriangleMesh.create_box(0.1, 0.1, 0.002).translate([-0.05, -0.05, 0.0])
    blocker = o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 0.01).translate([-0.1, -0.1, 0.0])
    camera = Camera.from_fov(look_at([0.0, 0.0, 0.4], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 40, 30)
    scene = nbv.PosedMeshes(target, [blocker])
    lifted, aside = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.2])), pin.SE3(np.eye(3), np.array([1.0, 0.0, 0.2]))
    hidden, _ = scene.target_hits(camera, [pin.SE3.Identity(), lifted])
    seen, normals = scene.target_hits(camera, [pin.SE3.Identity(), aside])
    assert len(hidden) == 0 and len(seen) > 50
    assert np.allclose(seen[:, 2], 0.002, atol=1e-6) and np.allclose(np.abs(normals[:, 2]), 1.0)


def test_the_best_of_several_starts_is_feasible_even_when_an_infeasible_start_scores_better():
    constraints = [{"type": "ineq", "fun": lambda x: x[0] - 1.0}]
    x, value = nbv._best_of(lambda x: float(x[0] ** 2), [np.array([0.0]), np.array([2.0])], constraints, None)
    assert x[0] == pytest.approx(1.0, abs=1e-3) and value == pytest.approx(1.0, abs=1e-2)


@pytest.fixture(scope="module")
def half_seen_plate():
    """A test CFP whose ground truth is known (the completion an oracle) and half of which was seen."""
    plate = plates.plate("cfp", "test", 0)
    truth = plate.ground_truth
    along = np.linalg.eigh(np.cov((truth - truth.mean(axis=0)).T))[1][:, 2]
    first = (truth - truth.mean(axis=0)) @ along < 0
    return plate, truth[first], truth[~first], nbv.regions(truth[first], truth), nbv.reconstruct(truth)


def test_nbv_on_a_plate_whose_unseen_half_is_known_picks_a_view_that_sees_it(half_seen_plate):
    plate, _, unseen, found, omega = half_seen_plate
    centre = plate.ground_truth.mean(axis=0)
    start = Camera.from_fov(look_at(centre + [0.0, 0.0, 0.4], centre))
    decision = nbv.next_best_view(found, omega, start)
    assert decision.gain > 0
    distance = np.linalg.norm(decision.camera.pose.translation - centre)
    assert nbv.VIEW_DISTANCE[0] - 1e-3 <= distance <= nbv.VIEW_DISTANCE[1] + 1e-3
    assert decision.camera.sees(found.centres).all()  # the whole plate in the image, not just its centre
    captured = plates.partial_view(plate.mesh, decision.camera, np.random.default_rng(0))
    assert plates.coverage(unseen, captured, thickness=plate.thickness) > 0.5


def test_nbc_stays_within_the_joint_limits_collision_free_and_its_view_is_not_hidden_by_the_arm(half_seen_plate):
    plate, _, _, found, omega = half_seen_plate
    cell = scanning.HeldScan(plate)
    q = cell.handed_over(np.random.default_rng(3))
    decision = nbv.next_best_configuration(found, omega, cell.held, q)
    assert cell.robot.within_limits(decision.q) and not cell.held.world.in_collision(decision.q)
    points, normals, eye = cell.held.capture(decision.q, omega)  # the arm's links in the way
    assert decision.gain == pytest.approx(nbv.gain(found, points, normals, eye)) and decision.gain > 0
    pose = cell.held.plate_pose(decision.q)
    placed = found.centres @ pose.rotation.T + pose.translation
    assert cell.held.camera.sees(placed).all()  # not a piece of the plate brought up to the lens
    distance = np.linalg.norm(placed.mean(axis=0) - cell.held.camera.pose.translation)
    assert nbv.VIEW_DISTANCE[0] - 1e-3 <= distance <= nbv.VIEW_DISTANCE[1] + 1e-3


def test_scanning_by_the_dimensional_baseline_covers_a_test_plate_within_six_views_and_coverage_only_grows():
    run = scanning.scan_nbv(plates.plate("cfp", "test", 1), "dimensional", None, np.random.default_rng(0))
    assert run.success and run.captures <= 6
    assert np.all(np.diff(run.coverage) >= -1e-9) and len(run.decision_s) == len(run.coverage) - 1
    assert len(run.new) == len(run.coverage) and run.new[0] == 1.0 > max(run.new[1:])  # the stop rule's measure
    assert len(run.mesh.triangles) > 100  # the final cloud's mesh


def test_an_unknown_method_or_a_missing_network_is_named():
    plate = plates.plate("cfp", "test", 0)
    with pytest.raises(ValueError, match="unknown scanning method 'best'"):
        scanning.scan_nbv(plate, "best", None, np.random.default_rng(0))
    with pytest.raises(ValueError, match="the proposed method needs the completion network"):
        scanning.scan_nbv(plate, "proposed", None, np.random.default_rng(0))


def test_a_solid_parts_regions_are_a_face_each_seen_only_from_its_side():
    """A test plate's truth is its mid-surface: one face seen is the region seen. A part from a
    mesh file is a solid, a bracket's two faces 2 mm apart: each face counts the points seen from
    its side, so the face not yet seen gains."""
    completed = square()
    observed = completed + [0.0, 0.0, 0.001]  # the top face, all of it, seen from above
    seen_from = np.tile([0.0, 0.0, 1.0], (len(observed), 1))
    plain, sided = nbv.regions(observed, completed), nbv.regions(observed, completed, seen_from=seen_from)
    assert sided.sided and not plain.sided and len(sided.centres) == 2 * len(plain.centres)
    top = sided.normals[:, 2] > 0
    assert top.sum() == len(plain.centres) and np.all(sided.counts[~top] == 0)
    assert sorted(sided.counts[top]) == sorted(plain.counts)
    normals, below, over = np.tile([0.0, 0.0, 1.0], (len(completed), 1)), [0.0, 0.0, -0.4], [0.0, 0.0, 0.4]
    assert nbv.gain(plain, completed, normals, below) == nbv.gain(plain, completed, normals, over)  # a normal is a line
    assert nbv.gain(sided, completed, normals, below) > 2 * max(nbv.gain(sided, completed, normals, over), 1.0)
    kept = sided[sided.centres[:, 0] > 0]
    assert kept.sided and len(kept.centres) == np.count_nonzero(sided.centres[:, 0] > 0)


def test_a_handed_over_part_is_in_sight_not_hidden_by_the_arm(tmp_path):
    """Handed over with only its centre in the camera's frustum, a bracket hanging below the hand
    was hidden by the arm above it (seeds 6, 7 and 9 here): no point in the view, and the tree
    captured the same empty view ten times."""
    from shokunin.skills.geometry.raycast import raycast

    path = tmp_path / "bracket.stl"
    o3d.io.write_triangle_mesh(str(path), plates.bracket(2))
    part = plates.part(str(path))
    cell = scanning.HeldScan(part)
    for seed in range(10):
        q = cell.handed_over(np.random.default_rng(seed))
        placed = o3d.geometry.TriangleMesh(part.mesh).transform(cell.held.plate_pose(q).homogeneous)
        seen = np.count_nonzero(raycast([placed, *cell.held.occluders(q)], cell.held.camera).mesh == 0)
        bare = len(raycast([placed], cell.held.camera).points)
        assert bare > 0 and seen >= nbv.IN_SIGHT * bare, seed
