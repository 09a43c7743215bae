"""The thesis's mappings on meshes a user brings: open (not watertight), with a hole in it, made
of triangles as an STL file has them. Every method maps a drawing that stays on the surface; a
stroke over the hole leaves the surface; unfolding takes the disc round the drawing."""

import numpy as np
import pytest

from shokunin.skills.draw.mapping import METHODS, MappingError, TargetSurface, map_strokes
from shokunin.skills.draw.strokes import Stroke, resample

STEP = 0.002  # m: the patch's grid


def bumpy_patch_with_a_hole(hole_at=(0.04, 0.0), hole_radius=0.012) -> tuple[np.ndarray, np.ndarray]:
    """A gently curved open sheet, 160 × 160 mm, with a round hole: triangles over a grid, those
    whose corners lie in the hole left out."""
    xs = np.arange(-0.08, 0.08 + 1e-9, STEP)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    height = 0.02 * np.cos(gx / 0.1) * np.cos(gy / 0.12)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), height.ravel()])
    n = len(xs)
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    triangles = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    in_hole = np.linalg.norm(vertices[:, :2] - hole_at, axis=1) < hole_radius
    return vertices, triangles[~in_hole[triangles].any(axis=1)]


def circle(radius: float) -> Stroke:
    angles = np.linspace(0, 2 * np.pi, 91)
    return resample(Stroke(radius * np.column_stack([np.cos(angles), np.sin(angles)])), 0.002)


@pytest.fixture(scope="module")
def patch():
    return TargetSurface.from_mesh(bumpy_patch_with_a_hole())


@pytest.mark.parametrize("method", METHODS)
def test_every_method_maps_a_circle_beside_the_hole_of_an_open_sheet(patch, method):
    origin = np.array([-0.03, 0.0, 0.03])  # over the sheet, 70 mm from the hole's centre
    mapped = map_strokes([circle(0.015)], patch, method, origin).strokes[0]
    centre = mapped.points.mean(axis=0)
    assert np.linalg.norm(centre[:2] - origin[:2]) < 0.003
    radii = np.linalg.norm(mapped.points[:, :2] - centre[:2], axis=1)
    assert np.all(np.abs(radii - 0.015) < 0.0015)  # the sheet is gently curved: nearly the flat circle
    assert np.all(mapped.normals[:, 2] > 0.9)  # its winding says where outside is: up


def test_a_stroke_over_the_hole_leaves_the_surface(patch):
    line = resample(Stroke(np.array([[-0.02, 0.0], [0.02, 0.0]])), 0.002)
    with pytest.raises(MappingError, match="leaves the surface"):
        map_strokes([line], patch, "EI-P", np.array([0.04, 0.0, 0.05]))  # from the hole's middle


@pytest.mark.parametrize("method", ["SI", "II"])
def test_unfolding_beside_the_hole_takes_the_disc_round_the_drawing_and_a_stroke_over_it_leaves(patch, method):
    """The sheet facing the drawing has a hole: not a disc, so the part within the drawing's
    reach is unfolded; a circle round the hole's edge then runs off it where the hole is."""
    with pytest.raises(MappingError, match="the stroke leaves the unfolded surface"):
        map_strokes([circle(0.02)], patch, method, np.array([0.04, 0.025, 0.03]))
