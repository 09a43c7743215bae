"""Stroke mapping: every method on known surfaces against analytic answers, the metrics on
hand-built cases with real geodesics, and the reasons a mapping fails."""

import numpy as np
import pytest

from shokunin.skills.draw.mapping import METHODS, MappedStroke, Mapping, MappingError, TargetSurface, map_strokes
from shokunin.skills.draw.stroke_metrics import GeodesicMesh, mapping_errors
from shokunin.skills.draw.strokes import Stroke, lattice, resample
from shokunin.skills.geometry.meshes import drawing_surface
from shokunin.skills.geometry.scanner import surface_cloud


@pytest.fixture(scope="module")
def box():
    mesh = drawing_surface("box")
    return mesh, TargetSurface.from_mesh(mesh)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_maps_a_lattice_on_a_plane_without_deformation(box, method):
    mesh, surface = box
    strokes = lattice(0.03, 3, 31)
    mapping = map_strokes(strokes, surface, method, np.array([0.0, 0.0, 0.12]))
    assert len(mapping.strokes) == 6 and all(len(m.points) == 31 for m in mapping.strokes)
    for mapped, stroke in zip(mapping.strokes, strokes):
        assert np.allclose(mapped.points[:, 2], 0.1, atol=2e-4)  # on the top face
        assert np.allclose(
            mapped.points[:, :2], stroke.points, atol=1e-3 if method == "SI" else 5e-4
        )  # where the drawing says
        assert np.allclose(mapped.normals, [0, 0, 1], atol=0.02)
    errors = mapping_errors(mapping, mesh).averages()
    # SI takes the nearest vertex of the unfolding (its mesh is split to 1.5 mm edges), so its steps
    # vary by up to an edge: the method's known roughness, not a deformation
    assert (
        errors["e_l"] < (0.5 if method == "SI" else 2e-3)
        and errors["e_g"] < 3e-4
        and errors["e_alpha"] < (5.0 if method == "SI" else 0.5)
    )


@pytest.fixture(scope="module")
def cylinder():
    mesh = drawing_surface("cylinder")  # lying along x, radius 50 mm
    return mesh, TargetSurface.from_mesh(mesh)


def arc_stroke(length=0.07, step=0.001):
    ys = np.arange(-length / 2, length / 2 + step / 2, step)
    return Stroke(np.column_stack([np.zeros_like(ys), ys]))


def test_ei_p_keeps_a_stroke_around_a_cylinder_its_length_and_on_the_circle(cylinder):
    mesh, surface = cylinder
    stroke = arc_stroke()
    mapping = map_strokes([stroke], surface, "EI-P", np.array([0.0, 0.0, 0.06]))
    points = mapping.strokes[0].points
    length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    assert length == pytest.approx(stroke.length, rel=2e-3)
    assert np.allclose(np.linalg.norm(points[:, 1:], axis=1), 0.05, atol=2e-4)  # on the circle (to the facets)
    assert np.allclose(points[:, 0], 0.0, atol=1e-4)  # straight around, not drifting along the axis
    angle = points[-1, 1] / 0.05
    assert np.arcsin(angle) * 2 * 0.05 == pytest.approx(stroke.length, rel=3e-3)  # it wraps round by its length


def test_the_projective_length_error_on_the_sphere_is_the_analytic_one():
    mesh = drawing_surface("sphere")
    surface = TargetSurface.from_mesh(mesh)
    half, radius = 0.03, 0.05
    xs = np.linspace(-half, half, 61)
    mapping = map_strokes(
        [Stroke(np.column_stack([xs, np.zeros_like(xs)]))], surface, "projective", np.array([0.0, 0.0, 0.06])
    )
    points = mapping.strokes[0].points
    assert np.allclose(points[:, 0], xs, atol=5e-5)  # dropped straight down (the local plane's normal at the top)
    mapped_length = mapping_errors(mapping, mesh)
    analytic = 2 * radius * np.arcsin(half / radius)  # the arc under a 60 mm chord-projection
    geodesic_total = (1 + mapped_length.e_l) * np.diff(xs)
    assert geodesic_total.sum() == pytest.approx(analytic, rel=2e-3)
    assert np.mean(mapped_length.e_l) == pytest.approx(analytic / (2 * half) - 1, abs=2e-3)


def test_strokes_keep_their_layout_and_ends_on_curved_surfaces(cylinder):
    mesh, surface = cylinder
    strokes = [Stroke(np.array([[-0.02, 0.0], [0.02, 0.0]])), Stroke(np.array([[-0.02, 0.03], [0.02, 0.03]]))]
    mapping = map_strokes(strokes, surface, "EI-Q", np.array([0.0, 0.0, 0.06]))
    first, second = (m.points for m in mapping.strokes)
    assert np.linalg.norm(first[-1] - first[0]) == pytest.approx(0.04, abs=5e-4)  # along the axis: straight
    geodesic = GeodesicMesh(mesh, np.vstack([first[0], second[0]]))
    assert geodesic.distance(0, 1) == pytest.approx(0.03, rel=5e-3)  # 30 mm apart around the surface
    assert len(mapping.connectors) == 2


def test_on_a_point_cloud_ei_p_follows_the_scanned_cylinder():
    cloud = surface_cloud("cylinder")
    surface = TargetSurface.from_cloud(cloud, viewpoint=np.array([0.0, 0.0, 0.55]))
    mapping = map_strokes([arc_stroke(0.06)], surface, "EI-P", np.array([0.0, 0.0, 0.05]))
    points = mapping.strokes[0].points
    assert np.allclose(np.linalg.norm(points[:, 1:], axis=1), 0.05, atol=3e-4)  # within the scanner's noise
    assert np.linalg.norm(np.diff(points, axis=0), axis=1).sum() == pytest.approx(0.06, rel=0.01)
    assert np.all(mapping.strokes[0].normals[:, 2] > 0.5)  # outward, towards the scanner


def test_conformal_methods_unroll_a_scanned_cylinder_through_its_image_grid_mesh():
    import igl

    surface = TargetSurface.from_cloud(surface_cloud("cylinder"), viewpoint=np.array([0.0, 0.0, 0.55]))
    vertices, triangles = surface.view_mesh()
    assert len(igl.boundary_loop_all(triangles)) == 1  # one border: a disc, though the scan has gaps
    assert np.all(np.abs(np.linalg.norm(vertices[:, 1:], axis=1) - 0.05) < 3e-4)  # on the scanned surface
    mapping = map_strokes([arc_stroke(0.06)], surface, "II", np.array([0.0, 0.0, 0.05]))
    points = mapping.strokes[0].points
    assert np.allclose(np.linalg.norm(points[:, 1:], axis=1), 0.05, atol=3e-4)
    assert np.linalg.norm(np.diff(points, axis=0), axis=1).sum() == pytest.approx(
        0.06, rel=0.01
    )  # a cylinder unrolls isometrically


def test_failures_name_their_reason(box, cylinder):
    _, surface = box
    long = Stroke(np.array([[0.0, 0.0], [0.3, 0.0]]))
    with pytest.raises(MappingError, match="misses the surface"):
        map_strokes([long], surface, "projective", np.array([0.0, 0.0, 0.12]))
    open_sheet = (
        np.array([[-0.02, -0.02, 0.01], [0.02, -0.02, 0.01], [0.02, 0.02, 0.01], [-0.02, 0.02, 0.01]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    with pytest.raises(
        MappingError, match="stroke 0 point 2[0-9]: the stroke leaves the surface"
    ):  # the sheet ends 20 mm out
        map_strokes(
            [resample(Stroke(np.array([[0.0, 0.0], [0.1, 0.0]])), 0.001)],
            TargetSurface.from_mesh(open_sheet),
            "EI-P",
            np.array([0.0, 0.0, 0.02]),
        )
    with pytest.raises(MappingError, match="unknown mapping method"):
        map_strokes([long], surface, "EI-X", np.zeros(3))
    ring = _annulus()
    with pytest.raises(MappingError, match="LSCM needs a disc"):  # a stroke whose reach takes in the whole ring
        map_strokes(
            [Stroke(np.array([[0.0, 0.0], [0.05, 0.0]]))],
            TargetSurface.from_mesh(ring),
            "SI",
            np.array([0.03, 0.0, 0.01]),
        )


def _annulus(inner=0.02, outer=0.04, segments=64):
    """A flat ring: not a disc."""
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = lambda r: np.column_stack([r * np.cos(angles), r * np.sin(angles), np.zeros(segments)])  # noqa: E731
    vertices = np.vstack([ring(inner), ring(outer)])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    triangles = np.vstack([np.column_stack([k, k + segments, k1]), np.column_stack([k1, k + segments, k1 + segments])])
    return vertices, triangles


def test_metrics_on_hand_built_mappings():
    mesh = drawing_surface("box")
    source = lattice(0.02, 3, 21)
    exact = [
        MappedStroke(np.column_stack([s.points, np.full(21, 0.1)]), np.tile([0, 0, 1.0], (21, 1)), s.points)
        for s in source
    ]
    errors = mapping_errors(Mapping("hand", exact), mesh)
    assert (
        np.allclose(errors.e_l, 0.0, atol=5e-5)
        and np.allclose(errors.e_g, 0.0, atol=1e-9)
        and np.allclose(errors.e_alpha, 0.0, atol=1e-6)
    )
    assert len(errors.e_g) == 9  # 3 × 3 crossings
    stretched = [
        MappedStroke(np.column_stack([s.points * 1.1, np.full(21, 0.1)]), m.normals, s.points)
        for s, m in zip(source, exact)
    ]
    errors = mapping_errors(Mapping("hand", stretched), mesh)
    assert np.allclose(errors.e_l, 0.1, atol=5e-5)  # (points are placed on the mesh in float32)
    assert np.allclose(errors.e_alpha, 0.0, atol=1e-6)  # scaling keeps the angles
    sheared = [
        MappedStroke(
            np.column_stack([s.points @ np.array([[1.0, 0.0], [0.2, 1.0]]), np.full(21, 0.1)]), m.normals, s.points
        )
        for s, m in zip(source, exact)
    ]
    assert mapping_errors(Mapping("hand", sheared), mesh).averages()["e_alpha"] == pytest.approx(
        np.degrees(np.arctan(0.2)), rel=0.05
    )


def test_geodesics_run_over_the_surface_not_through_it():
    mesh = drawing_surface("box")
    geodesic = GeodesicMesh(
        mesh, np.array([[0.04, 0.0, 0.1], [0.05, 0.0, 0.09]])
    )  # top face and side face, 10 mm from the edge each
    assert geodesic.distance(0, 1) == pytest.approx(0.02, rel=1e-6)  # over the edge: 20 mm, not the 14 mm chord
