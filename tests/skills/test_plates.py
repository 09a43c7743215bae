"""Synthetic plates and the simulated scanner (thesis §4.4): the shapes' sizes and solidity, the
ground truth on the mid-surface, visibility within ψ̄, occlusion, the frustum, the scanner's
disturbances, registration errors, coverage, and the training pairs' determinism and frame."""

import dataclasses

import numpy as np
import open3d as o3d
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.geometry.meshes import box_mesh
from shokunin.skills.geometry.raycast import raycast
from shokunin.skills.geometry.scanner import SHINY_METAL
from shokunin.skills.scan import plates
from shokunin.skills.scan.plates import coverage, merge_views, partial_view, visible

MM = 1e-3
DOWN = np.array([0.0, 1.0, 0.0])  # an `up` for cameras above the plate looking down z


def scene(mesh: o3d.geometry.TriangleMesh) -> o3d.t.geometry.RaycastingScene:
    found = o3d.t.geometry.RaycastingScene()
    found.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return found


def thicknesses(plate: plates.Plate) -> np.ndarray:
    """The solid's thickness through each ground-truth point, along the mid-surface's normal."""
    normals = scene(plate.midsurface).compute_closest_points(o3d.core.Tensor(plate.ground_truth.astype(np.float32)))
    normals = normals["primitive_normals"].numpy()
    solid = scene(plate.mesh)
    rays = [np.hstack([plate.ground_truth, sign * normals]).astype(np.float32) for sign in (1.0, -1.0)]
    return sum(solid.cast_rays(o3d.core.Tensor(r))["t_hit"].numpy() for r in rays)


def above(distance: float = 0.4, **kwargs) -> Camera:
    """A camera ``distance`` above the origin looking down, world y up in its image."""
    return Camera.from_fov(look_at(np.array([0.0, 0.0, distance]), np.zeros(3), DOWN), **kwargs)


@pytest.fixture(scope="module")
def cfps():
    return [plates.cfp(np.random.default_rng(seed)) for seed in range(4)]


@pytest.fixture(scope="module")
def claps():
    return [plates.clap(np.random.default_rng(seed), element) for seed, element in enumerate(("disc", "ring", "ring"))]


def test_cfp_sizes_solid_and_thickness(cfps):
    for plate in cfps:
        assert 150 * MM <= plate.length <= 250 * MM and 5 * MM <= plate.width <= 15 * MM
        assert 1 * MM <= plate.thickness <= 3 * MM
        assert plate.mesh.is_watertight() and not plate.mesh.is_self_intersecting()
        # bending keeps the blank's size: mid-surface area l·w, volume l·w·h, thickness h throughout
        assert plate.midsurface.get_surface_area() == pytest.approx(plate.length * plate.width, rel=0.02)
        assert plate.mesh.get_volume() == pytest.approx(plate.length * plate.width * plate.thickness, rel=0.02)
        assert np.median(thicknesses(plate)) == pytest.approx(plate.thickness, rel=0.02)
        extent = np.ptp(plate.ground_truth, axis=0)
        assert 0.8 * plate.length <= extent[0] <= plate.length  # bent: the chord is shorter than the strip
        assert extent[2] > 2 * plate.thickness  # ... and it is bent out of its plane
        assert np.allclose(plate.mesh.get_axis_aligned_bounding_box().get_center(), 0.0, atol=3 * MM)


def test_clap_sizes_solid_holes_and_thickness(claps):
    for plate, element in zip(claps, ("disc", "ring", "ring"), strict=True):
        assert plate.kind == "clap" and 10 * MM <= plate.width <= 20 * MM and 1 * MM <= plate.thickness <= 3 * MM
        assert 140 * MM <= plate.length <= 260 * MM
        mesh = plate.mesh
        assert mesh.is_watertight() and (element == "disc" or not mesh.is_self_intersecting())  # slow: rings only
        genus = (2 - (len(mesh.vertices) - len(_edges(mesh)) + len(mesh.triangles))) // 2
        spans = (plate.length - plate.width) / plate.width  # elements - 1 = spans / (pitch / d), pitch 0.75–0.9 d
        assert genus == 0 if element == "disc" else spans / 0.9 + 1 <= genus <= spans / 0.75 + 1  # a hole a ring
        assert np.median(thicknesses(plate)) == pytest.approx(plate.thickness, rel=0.03)
        extent = np.ptp(plate.ground_truth, axis=0)
        assert 0.9 * plate.length <= extent[0] <= plate.length + 1 * MM and extent[2] > 2 * plate.thickness


def _edges(mesh: o3d.geometry.TriangleMesh) -> np.ndarray:
    t = np.asarray(mesh.triangles)
    return np.unique(np.sort(np.vstack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1), axis=0)


def test_shapes_are_deterministic_and_the_splits_differ():
    a, b = plates.cfp(np.random.default_rng(7)), plates.cfp(np.random.default_rng(7))
    assert np.array_equal(np.asarray(a.mesh.vertices), np.asarray(b.mesh.vertices))
    assert np.array_equal(a.ground_truth, b.ground_truth)
    train, again = plates.plate("clap", "train", 3), plates.plate("clap", "train", 3)
    test = plates.plate("clap", "test", 3)
    assert np.array_equal(train.ground_truth, again.ground_truth)
    assert train.length != test.length and not np.allclose(train.ground_truth, test.ground_truth)
    train.mesh.translate([1.0, 0.0, 0.0])  # a caller's copy: the dataset's shape stays put
    assert np.allclose(np.asarray(plates.plate("clap", "train", 3).mesh.vertices), np.asarray(again.mesh.vertices))


@pytest.mark.parametrize(
    "args, named", [(("cpf", "train", 0), "'cpf'"), (("cfp", "tets", 0), "'tets'"), (("cfp", "train", -1), "-1")]
)
def test_bad_dataset_names_are_refused_by_name(args, named):
    with pytest.raises(ValueError, match=named):
        plates.plate(*args)
    with pytest.raises(ValueError, match=named):
        plates.training_pair(*args, view=0, multi=False)


def test_ground_truth_is_2048_poisson_disk_points_of_the_mid_surface(cfps, claps):
    for plate in (cfps[0], claps[1]):
        truth = plate.ground_truth
        assert truth.shape == (2048, 3)
        on_mid = scene(plate.midsurface).compute_distance(o3d.core.Tensor(truth.astype(np.float32))).numpy()
        assert on_mid.max() < 0.1 * MM
        solid = scene(plate.mesh)
        query = o3d.core.Tensor(truth.astype(np.float32))
        assert (solid.compute_signed_distance(query).numpy() < 0).all()  # inside the solid ...
        to_faces = solid.compute_distance(query).numpy()
        assert to_faces.max() <= plate.thickness / 2 + 0.1 * MM  # ... half its thickness from the faces
        spacing, _ = cKDTree(truth).query(truth, k=2)
        assert np.percentile(spacing[:, 1], 5) > 0.6 * np.median(spacing[:, 1])  # blue noise: no near neighbours


def test_look_at_and_the_frustum():
    pose = look_at(np.array([0.0, 0.0, 0.4]), np.zeros(3), DOWN)
    assert np.allclose(pose.rotation, [[1, 0, 0], [0, -1, 0], [0, 0, -1]])  # columns x right, y down, z ahead
    assert np.isclose(np.linalg.det(pose.rotation), 1.0)
    side = look_at(np.array([1.0, 0.0, 0.0]), np.zeros(3)).rotation  # looking along -x, z up: right is +y, down is -z
    assert np.allclose(side[:3, 1], [0, 0, -1]) and np.allclose(side[:3, 0], [0, 1, 0])
    assert np.allclose(
        look_at(np.zeros(3), np.array([0.0, 0.0, -1.0])).rotation[:3, 2], [0, 0, -1]
    )  # up along the sight
    with pytest.raises(ValueError, match="own position"):
        look_at(np.ones(3), np.ones(3))
    camera = Camera.from_fov(pose)
    half = np.tan(camera.fov / 2) * 0.4  # half the view's width on the table
    points = np.array(
        [
            [0, 0, 0],
            [0, 0, 0.5],
            [0.99 * half, 0, 0],
            [1.01 * half, 0, 0],
            [0, 0.74 * half, 0],
            [0, 0.76 * half, 0],
            [0, 0, -1.5],
            [0, 0, -1.7],
        ]
    )
    assert camera.sees(points).tolist() == [True, False, True, False, True, False, True, False]
    with pytest.raises(ValueError, match="rigid"):
        Camera.from_fov(pin.SE3(np.diag([2.0, 1.0, 1.0]), np.zeros(3)))


def test_raycast_hits_what_the_camera_sees_with_pixels_right_and_down():
    camera = Camera.from_fov(look_at(np.array([0.0, 0.0, 0.4]), np.zeros(3), DOWN))
    vertices, triangles = box_mesh(0.05, 0.05, 0.01)
    right = (vertices + [0.05, 0.0, 0.0], triangles)  # camera x is world x
    hits = raycast([right], camera)
    assert len(hits.points) > 100 and camera.sees(hits.points).all() and (hits.mesh == 0).all()
    top = hits.normals[:, 2] > 1 - 1e-6
    assert top.mean() > 0.9 and np.allclose(hits.points[top, 2], 0.005, atol=1e-6)  # the top, and a little side
    pixels = hits.points - camera.pose.translation
    assert (pixels @ camera.pose.rotation[:3, 0] > 0).all()  # in the image's right half
    assert camera.rays().shape == (camera.width * camera.height, 6)
    beyond = Camera.from_fov(camera.pose, far=0.3)
    assert len(raycast([right], beyond).points) == 0


def test_visibility_within_psi_edge_on_and_face_on(cfps):
    plate = cfps[1]
    tilted = Camera.from_fov(look_at(np.array([0.25, 0.1, 0.3]), np.zeros(3)))
    hits = raycast([plate.mesh], tilted)
    psi = np.radians(60.0)
    seen = plates.visible_mask(hits, tilted, psi)
    sight = hits.points - tilted.pose.translation
    angle = np.arccos(np.abs(np.einsum("ij,ij->i", sight, hits.normals)) / np.linalg.norm(sight, axis=1))
    assert (angle[seen] <= psi + 1e-9).all() and (~seen).any()  # some hits are too oblique, and dropped
    assert len(visible(hits, tilted, np.radians(75.0))) > len(visible(hits, tilted, np.radians(45.0)))
    face_on = visible(raycast([plate.mesh], above()), above())
    edge = Camera.from_fov(look_at(np.array([0.0, 0.4, 0.0]), np.zeros(3)))  # along the width: the 1–3 mm edge
    edge_on = visible(raycast([plate.mesh], edge), edge)
    assert len(face_on) > 500 and len(edge_on) < 0.25 * len(face_on)


def test_an_occluder_hides_the_plate_behind_it(cfps):
    plate, camera = cfps[0], above()
    vertices, triangles = box_mesh(0.06, 0.1, 0.01)
    blocker = (vertices + [0.0, 0.0, 0.1], triangles)  # a 60 mm wide block, its top 0.295 m below the camera
    clear = visible(raycast([plate.mesh], camera), camera)
    hits = raycast([plate.mesh, blocker], camera)
    hidden = visible(hits, camera)
    assert (hits.mesh == 1).sum() > 100 and set(np.unique(hits.mesh)) == {0, 1}

    def slope(points):  # |x| / depth of the line of sight; the block stops those below 0.03 / 0.295
        return np.abs(points[:, 0]) / (0.4 - points[:, 2])

    edge = 0.03 / 0.295
    assert (slope(clear) < 0.95 * edge).sum() > 100 and not (slope(hidden) < edge).any()
    assert (slope(hidden) > 1.05 * edge).sum() == (slope(clear) > 1.05 * edge).sum()  # the rest is untouched


def shiny(**changes) -> plates.Material:
    return dataclasses.replace(SHINY_METAL, **changes)


def test_the_scanners_disturbances(cfps):
    plate, camera = cfps[2], above()
    clean = visible(raycast([plate.mesh], camera), camera)
    exact = partial_view(plate.mesh, camera, np.random.default_rng(0), shiny(missing=0.0, outliers=0.0, noise=0.0))
    assert np.array_equal(exact, clean)
    scattered = partial_view(
        plate.mesh, camera, np.random.default_rng(0), shiny(missing=0.2, outliers=0.0, noise=0.0, patch_radius=0.0)
    )
    assert len(scattered) == pytest.approx(0.8 * len(clean), rel=0.06)
    patchy = partial_view(plate.mesh, camera, np.random.default_rng(0), shiny(missing=0.2, outliers=0.0, noise=0.0))
    lost = clean[cKDTree(patchy).query(clean)[0] > 1e-9]
    assert 0.2 * len(clean) <= len(lost) <= 0.3 * len(clean)
    assert np.median(cKDTree(lost).query(lost, k=2)[0][:, 1]) < 2 * np.median(cKDTree(clean).query(clean, k=2)[0][:, 1])
    strays = partial_view(plate.mesh, camera, np.random.default_rng(0), shiny(missing=0.0, outliers=0.05, noise=0.0))
    extra = strays[len(clean) :]
    assert len(extra) == pytest.approx(0.05 * len(clean), rel=0.4)
    off = scene(plate.mesh).compute_distance(o3d.core.Tensor(extra.astype(np.float32))).numpy()
    assert np.median(off) > 2 * MM and off.max() < SHINY_METAL.outlier_span + 1 * MM
    noisy = partial_view(plate.mesh, camera, np.random.default_rng(0), shiny(missing=0.0, outliers=0.0, noise=0.4 * MM))
    shift = noisy - clean
    along = np.einsum("ij,ij->i", shift, _unit(clean - camera.pose.translation))
    assert np.std(along) == pytest.approx(0.4 * MM, rel=0.1)
    assert np.allclose(np.linalg.norm(shift, axis=1), np.abs(along))  # along the lines of sight
    again = partial_view(plate.mesh, camera, np.random.default_rng(5))
    assert np.array_equal(again, partial_view(plate.mesh, camera, np.random.default_rng(5)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_merge_views_union_and_registration_errors(cfps):
    cloud = cfps[0].ground_truth
    same = merge_views([cloud, cloud], np.random.default_rng(0), 0.0, 0.0)
    assert np.array_equal(same, np.vstack([cloud, cloud]))
    turn, shift = np.radians(1.0), 1.5 * MM
    merged = merge_views([cloud, cloud, cloud], np.random.default_rng(1), turn, shift)
    for view in np.split(merged, 3):
        assert np.linalg.norm(view.mean(axis=0) - cloud.mean(axis=0)) == pytest.approx(shift)
        rotation, _ = Rotation.align_vectors(view - view.mean(axis=0), cloud - cloud.mean(axis=0))
        assert rotation.magnitude() == pytest.approx(turn)


def test_coverage(cfps):
    plate = cfps[0]
    truth = plate.ground_truth
    assert coverage(truth, truth) == 1.0
    assert coverage(truth, truth + [1.0, 0.0, 0.0]) == 0.0 and coverage(truth, np.zeros((0, 3))) == 0.0
    assert coverage(truth, truth[truth[:, 0] < np.median(truth[:, 0])]) == pytest.approx(0.5, abs=0.03)
    normals = scene(plate.midsurface).compute_closest_points(o3d.core.Tensor(truth.astype(np.float32)))
    face = truth + 1.4 * MM * normals["primitive_normals"].numpy()  # a face 1.4 mm off the mid-surface
    assert coverage(truth, face) < 0.3 and coverage(truth, face, thickness=2.8 * MM) > 0.99
    camera = above(width=320, height=240)
    seen = visible(raycast([plate.mesh], camera), camera)
    assert plate.coverage(seen) > 0.9  # one face seen face-on covers the thin ground truth
    with pytest.raises(ValueError, match="observed"):
        coverage(truth, np.zeros(3))


def test_training_pairs_are_deterministic_and_in_one_frame():
    partial, complete = plates.training_pair("cfp", "train", 11, 0, False)
    again, _ = plates.training_pair("cfp", "train", 11, 0, False)
    assert complete.shape == (2048, 3) and np.array_equal(partial, again)
    multi, complete_multi = plates.training_pair("cfp", "train", 11, 0, True)
    other, _ = plates.training_pair("cfp", "train", 11, 1, False)
    assert len(partial) >= plates.MIN_VIEW_POINTS and not np.array_equal(partial, other)
    shape = plates.plate("cfp", "train", 11)
    for cloud, truth in ((partial, complete), (multi, complete_multi)):
        near = cKDTree(truth).query(cloud)[0]
        assert np.mean(near < shape.thickness / 2 + 5 * MM) > 0.95  # the partial lies on the complete cloud
        assert np.allclose(radii(truth), radii(shape.ground_truth))  # the shape's ground truth, moved
    _, test_complete = plates.training_pair("cfp", "test", 11, 0, False)
    assert not np.allclose(radii(test_complete), radii(complete))


def radii(cloud: np.ndarray) -> np.ndarray:
    """The points' sorted distances from their centroid: the same for a cloud moved rigidly."""
    return np.sort(np.linalg.norm(cloud - cloud.mean(axis=0), axis=1))


@pytest.mark.parametrize("legs", [1, 2])
def test_a_bracket_is_a_closed_bent_sheet_of_its_size(legs):
    mesh = plates.bracket(legs)  # issue 38's part: 180 x 16 x 52 mm of 2 mm sheet, as an L or a U
    assert mesh.is_watertight() and mesh.is_orientable()
    assert np.allclose(mesh.get_axis_aligned_bounding_box().get_extent(), [0.18, 0.016, 0.052], atol=1e-6)
    strip = 0.18 + legs * (0.052 - 0.002) - legs * (2 - np.pi / 2) * 0.003  # the centreline, its bends rounded
    assert mesh.get_volume() == pytest.approx(strip * 0.016 * 0.002, rel=0.01)
    with pytest.raises(ValueError, match="1 leg"):
        plates.bracket(3)


@pytest.mark.parametrize("legs", [1, 2])
def test_a_mesh_part_is_held_by_an_end_of_its_sheet_across_its_thickness(tmp_path, legs):
    """A bent bracket's principal axes are not its sheet's: held by them (as a flat plate is) the
    fingers closed on air beside a leg, the palm over its face."""
    path = tmp_path / "bracket.stl"
    o3d.io.write_triangle_mesh(str(path), plates.bracket(legs))
    part = plates.part(str(path))
    tcp = plates.end_grasp(part, 0.01).inverse()  # plate_T_tcp
    solid = scene(part.mesh)
    at = o3d.core.Tensor(tcp.translation[None].astype(np.float32))
    assert -0.0011 < solid.compute_signed_distance(at).numpy()[0] < -0.0005  # inside the 2 mm sheet, near its middle
    normal = solid.compute_closest_points(at)["primitive_normals"].numpy()[0]
    fingers, tool = tcp.rotation[:, 1], tcp.rotation[:, 2]
    assert abs(normal @ fingers) > 0.99 and abs(normal @ tool) < 0.05  # across the sheet; the tool axis along it
    back = np.hstack([tcp.translation, -tool]).astype(np.float32)[None]
    assert 0.007 < solid.cast_rays(o3d.core.Tensor(back))["t_hit"].numpy()[0] < 0.0105  # 10 mm in from the end
