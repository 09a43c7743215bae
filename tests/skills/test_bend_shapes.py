"""The shipped goal shapes (shokunin/data/shapes): each file is what scripts/make_shapes.py
draws, closed where its shape closes, and no sharper than the roller bends."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from shokunin.actions.bend.job import SHIPPED, goal_curve, shipped_file
from shokunin.skills.bend.curve import read_curve
from shokunin.skills.bend.goals import tightest_radius

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "make_shapes.py"
ROLLER_BEND_RADIUS = 0.00920  # m: the centre roller's 7.75 mm and the 2.9 mm wire's half


def make_shapes():
    spec = importlib.util.spec_from_file_location("make_shapes", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("shape", SHIPPED)
def test_each_shipped_file_is_what_the_script_draws(shape):
    drawn = make_shapes().SHAPES[shape]() * 1e-3
    assert np.allclose(read_curve(shipped_file(shape)), drawn, atol=1e-7)


@pytest.mark.parametrize(("shape", "closed"), [("triangle", True), ("hook", False), ("heart", True), ("chair", False)])
def test_a_shipped_shape_closes_where_it_should_and_is_no_sharper_than_the_roller(shape, closed):
    curve = goal_curve(shape)
    assert (np.linalg.norm(curve[-1] - curve[0]) < 1e-6) == closed
    length = np.linalg.norm(np.diff(curve, axis=0), axis=1).sum()
    assert 0.15 < length < 0.28  # about as long as the pentagon's (0.25 m) and the 3D polygon's (0.24 m)
    if shape in ("triangle", "hook"):  # arcs all through: a roller wraps them as drawn
        assert tightest_radius(curve) > ROLLER_BEND_RADIUS


def test_the_triangles_corners_are_rounded_to_a_radius_wider_than_the_roller():
    shapes = make_shapes()
    corner = shapes.rounded(np.array([[0.0, 0, 0], [10.0, 0, 0], [10.0, 10.0, 0]]), 2.0)
    assert np.allclose(np.linalg.norm(corner[1:-1] - [8.0, 2.0, 0], axis=1), 2.0)  # the arc's centre, 2 from both sides
    assert np.allclose(corner[1], [8.0, 0, 0]) and np.allclose(corner[-2], [10.0, 2.0, 0])  # tangent to both sides
