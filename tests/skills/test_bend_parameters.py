"""The wire model and Algorithm 4's coarse-to-fine bending parameterization."""

import dataclasses
import itertools
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shokunin.skills.bend import curve as bend_curve
from shokunin.skills.bend import goals as bend_goals
from shokunin.skills.bend import parameters as bend_parameters
from shokunin.skills.bend.wire import Bend, BendingSet

R = 0.005 + 0.00075  # m: r_c 5 mm + r_w 0.75 mm (Table 5.2)
BENDER_RADIUS = 0.00775 + 0.00145  # m: the bend cell's machine and 2.9 mm wire


def test_a_single_right_angle_bend_is_the_analytic_arc_and_end_point():
    wire = BendingSet((Bend(0.05, np.pi / 2, 0.0),), 0.1, R).shape(1e-4)
    on_arc = (wire.s > 0.05) & (wire.s < 0.05 + R * np.pi / 2)
    centre = np.array([-R, 0.05, 0.0])  # the roller's axis: on the -x side of a wire laid along y
    assert np.allclose(np.linalg.norm(wire.points[on_arc] - centre, axis=1), R, atol=1e-9)
    straight_after = 0.1 - 0.05 - R * np.pi / 2
    assert np.allclose(wire.points[-1], [-R - straight_after, 0.05 + R, 0.0], atol=1e-9)
    assert np.allclose(wire.frames[-1][:, 1], [-1.0, 0.0, 0.0], atol=1e-9)  # the tangent turned towards -x


def test_bends_apart_give_one_shape_in_any_order_and_a_newer_arc_overrides_an_older():
    bends = [(0.03, 0.8, 0.3), (0.09, 1.2, -0.7), (0.15, 0.5, 2.0)]  # (position, angle, roll)
    shapes = []
    for order in itertools.permutations(range(3)):
        wire = BendingSet((), 0.2, R).shape(1e-4)
        for k in order:
            wire = wire.bent(bends[k][0], bends[k][1], bends[k][2], R)
        shapes.append(wire.points)
    assert max(np.abs(shape - shapes[0]).max() for shape in shapes) < 1e-9
    rolls = [roll for _, _, roll in bends]
    laid = BendingSet(tuple(Bend(p, a, t) for (p, a, _), t in zip(bends, np.diff(rolls, prepend=0.0))), 0.2, R)
    assert np.abs(laid.shape(1e-4).points - shapes[0]).max() < 1e-9  # laid arc by arc, the same wire
    coarse, fine = laid.shape(3e-3), laid.shape(1e-5)
    exact = np.column_stack([np.interp(coarse.s, fine.s, fine.points[:, i]) for i in range(3)])
    assert np.abs(coarse.points - exact).max() < 1e-8  # and exact at any sample spacing
    straight = BendingSet((), 0.2, R).shape(1e-4)
    twice = straight.bent(0.05, 0.6, 0.4, R).bent(0.05, 1.5, 0.4, R)  # pressed again, further
    once = straight.bent(0.05, 1.5, 0.4, R)
    assert np.abs(twice.points - once.points).max() < 1e-4  # within a sample: the newer arc took the older's place
    shifted = straight.bent(0.05, 0.6, 0.4, R).bent(0.052, 1.5, 0.4, R)  # over most of it, 2 mm on
    assert np.abs(shifted.points - once.points).max() > 1e-3  # its first 2 mm stay as the older arc bent them


def test_a_bend_off_the_wire_or_past_half_a_turn_is_refused():
    wire = BendingSet((), 0.1, R).shape()
    with pytest.raises(ValueError, match="off the wire"):
        wire.bent(0.12, 0.5, 0.0, R)
    with pytest.raises(ValueError, match="bend angle"):
        wire.bent(0.05, 4.0, 0.0, R)


def test_two_overlapping_arcs_merge_into_one_that_keeps_the_wire_direction():
    pivots = np.array(
        [[0, 0, 0], [0.05, 0, 0], [0.0515, 0.0015, 0.0007], [0.0515, 0.06, 0.004]]
    )  # two corners 2.2 mm apart
    bending = bend_parameters.arcs_through(pivots, R)
    assert len(bending.bends) == 1  # their arcs (tangents ~2.5 mm each) overlap: one bend
    wire = bending.shape(1e-4)
    goal_out = (pivots[3] - pivots[2]) / np.linalg.norm(pivots[3] - pivots[2])
    assert wire.frames[-1][:, 1] @ goal_out > np.cos(np.radians(0.1))
    apart = np.array([[0, 0, 0], [0.05, 0, 0], [0.05, 0.05, 0], [0.05, 0.05, 0.05]])
    assert len(bend_parameters.arcs_through(apart, R).bends) == 2


def test_a_curve_made_of_exact_arcs_is_recovered():
    truth = BendingSet(
        (
            Bend(0.03, np.radians(60), 0.0),
            Bend(0.08, np.radians(90), np.radians(45)),
            Bend(0.14, np.radians(30), np.radians(-120)),
        ),
        0.2,
        R,
    )
    goal = truth.shape(1e-4).points
    rough, fine = bend_parameters.parameterize(goal, R)
    assert len(fine.bending.bends) == 3
    assert fine.max_error < 2e-5 < rough.max_error  # the refinement finds what the coarse fit approximates
    for found, true in zip(fine.bending.bends, truth.bends):
        assert found.position == pytest.approx(true.position, abs=2e-4)
        assert found.angle == pytest.approx(true.angle, abs=np.radians(0.5))
    assert np.diff(fine.bending.rolls()) == pytest.approx(np.diff(truth.rolls()), abs=np.radians(0.5))


def test_on_a_random_spline_the_fit_stops_near_the_tolerance_and_the_refinement_lowers_the_error():
    goal = bend_goals.random_spline(3)
    rough, fine = bend_parameters.parameterize(goal, R, tolerance=5e-4)
    assert rough.mean_error <= 5e-4  # this spline's error falls with every pivot until ε stops the loop
    looser = bend_parameters.coarse(goal, R, tolerance=1e-3)
    assert looser.pivots < rough.pivots and looser.mean_error <= 1e-3  # it stops as soon as the error is within ε
    assert len(rough.bending.bends) <= rough.pivots  # merging only removes bends
    assert fine.mean_error < 0.7 * rough.mean_error
    assert fine.max_error < 0.5 * rough.max_error  # the mean alone left the far end 1.04 mm off (rough 1.21)
    assert not fine.bending.overlaps()  # eq. 5.4d
    assert all(0.0 <= b.angle <= np.pi for b in fine.bending.bends)


def test_the_pullback_is_the_derivative_of_a_pull_on_the_wire_by_every_parameter():
    """:meth:`Laid.pullback` against finite differences of Σ f_k · p_k on a 3D set of three
    bends, the first two with a straight after them (where a later bend's place matters)."""
    frame = Rotation.from_rotvec([0.2, 0.1, -0.3]).as_matrix()
    bends = (Bend(0.02, 0.8, 0.3), Bend(0.05, 1.2, -0.7), Bend(0.09, 0.5, 1.1))
    bending = BendingSet(bends, 0.13, R, np.array([0.01, 0.02, -0.01]), frame)
    forces = np.random.default_rng(0).normal(size=bending.laid(5e-4).wire.points.shape)
    d_position, d_angle, d_twist, force, moment = bending.laid(5e-4).pullback(forces)

    def pulled(changed: BendingSet) -> float:
        return float(np.sum(changed.shape(5e-4).points * forces))

    h = 1e-7
    for i, bend in enumerate(bending.bends):
        for name, exact in (("position", d_position), ("angle", d_angle), ("twist", d_twist)):
            bends = list(bending.bends)
            bends[i] = dataclasses.replace(bend, **{name: getattr(bend, name) + h})
            changed = dataclasses.replace(bending, bends=tuple(bends))
            assert exact[i] == pytest.approx((pulled(changed) - pulled(bending)) / h, rel=1e-4, abs=1e-5), (i, name)
    for axis in np.eye(3):
        shifted = dataclasses.replace(bending, start=bending.start + h * axis)
        turned = dataclasses.replace(bending, frame=Rotation.from_rotvec(h * axis).as_matrix() @ frame)
        assert force @ axis == pytest.approx((pulled(shifted) - pulled(bending)) / h, rel=1e-4)
        assert moment @ axis == pytest.approx((pulled(turned) - pulled(bending)) / h, rel=1e-4, abs=1e-5)


def test_the_refinement_with_its_exact_gradient_fits_as_well_as_with_finite_differences():
    goal = bend_goals.random_spline(0)
    rough = bend_parameters.coarse(goal, R, 5e-4)
    exact, finite = (bend_parameters.refine(goal, rough, exact_gradient=flag) for flag in (True, False))
    assert exact.mean_error < 0.4 * rough.mean_error and exact.max_error < 0.35 * rough.max_error
    assert exact.mean_error <= finite.mean_error * 1.05 and exact.max_error <= finite.max_error * 1.05
    assert not exact.bending.overlaps()


def test_uniform_sampling_uses_the_pivots_it_is_given():
    goal = bend_goals.random_spline(3)
    fit = bend_parameters.coarse(goal, R, 5e-4, uniform=12)
    assert fit.pivots == 12 and len(fit.bending.bends) <= 12


def test_a_closed_polygon_starts_from_pivots_that_do_not_turn_back():
    goal = bend_goals.pentagon()
    rough = bend_parameters.coarse(goal, R, 5e-4)
    turned = sorted(b.angle for b in rough.bending.bends if b.angle > 0.1)
    assert turned == pytest.approx([np.radians(72)] * 4, abs=np.radians(1))


def test_a_goal_that_is_not_a_curve_is_refused_with_what_is_wrong():
    with pytest.raises(ValueError, match="k × 3 finite"):
        bend_parameters.parameterize(np.array([[0, 0, 0], [np.nan, 0, 0]]), R)
    with pytest.raises(ValueError, match="length"):
        bend_parameters.parameterize(np.zeros((5, 3)), R)


def test_goal_shapes_have_their_sizes_and_random_splines_their_seeds():
    assert np.linalg.norm(np.diff(bend_goals.pentagon(), axis=0), axis=1).sum() == pytest.approx(0.25, abs=1e-6)
    assert np.linalg.norm(np.diff(bend_goals.polygon_3d(), axis=0), axis=1).sum() == pytest.approx(0.24, abs=1e-6)
    a, b = bend_goals.random_spline(5), bend_goals.random_spline(5)
    assert np.array_equal(a, b) and not np.array_equal(a, bend_goals.random_spline(6))
    assert np.linalg.norm(np.diff(a, axis=0), axis=1).sum() == pytest.approx(0.2, rel=1e-3)
    assert bend_goals.tightest_radius(a) >= bend_goals.MIN_SPLINE_RADIUS
    assert bend_goals.tightest_radius(bend_goals.helix(radius=0.02, pitch=0.0)) == pytest.approx(0.02, rel=0.01)


def hook(radius: float = 0.003) -> np.ndarray:
    """A hook (m): a 50 mm shank, a half turn of ``radius`` back beside it, 20 mm of straight."""
    shank = np.column_stack([np.zeros(500), np.linspace(0.0, 0.05, 500, endpoint=False), np.zeros(500)])
    t = np.linspace(0.0, np.pi, 400, endpoint=False)
    turn = np.column_stack([radius * (np.cos(t) - 1), 0.05 + radius * np.sin(t), np.zeros_like(t)])
    back = np.column_stack([np.full(200, -2 * radius), np.linspace(0.05, 0.03, 200), np.zeros(200)])
    return np.vstack([shank, turn, back])


def test_a_corner_sharper_than_the_roller_is_found_where_it_lies_along_the_curve():
    radius = BENDER_RADIUS
    ell = bend_parameters.resample(np.array([[0, 0, 0], [0.04, 0, 0], [0.04, 0.03, 0]]), 1e-4)
    (corner,) = bend_curve.sharp_corners(ell, radius)
    assert corner.at == pytest.approx(0.04, abs=1e-3) and np.degrees(corner.turn) == pytest.approx(90.0, abs=0.5)
    assert np.linalg.norm(ell[corner.index] - [0.04, 0, 0]) < 1e-3  # the point index is the goal's own
    (bent,) = bend_curve.sharp_corners(hook(0.003), radius)  # a 3 mm hook: tighter than the roller's 9.2 mm
    assert 0.05 <= bent.at <= 0.05 + 0.003 * np.pi and np.degrees(bent.turn) == pytest.approx(180.0, abs=3.0)
    assert bent.radius == pytest.approx(0.003, rel=0.1)
    assert bend_curve.sharp_corners(hook(0.015), radius) == []  # a 15 mm hook the roller can follow
    assert bend_curve.sharp_corners(bend_goals.helix(), radius) == []  # 20 mm radius


def test_a_fit_that_misses_the_goal_names_the_stretch_and_the_corner_the_roller_cannot_follow():
    goal = hook(0.003)
    _, fine = bend_parameters.parameterize(goal, BENDER_RADIUS)
    assert fine.rmse > 1.5e-3  # the roller's half turn is 12 mm wider than the hook's
    why = bend_parameters.misfit(goal, fine, 1.5e-3)
    assert "sharper than the roller's 9.2 mm radius" in why
    (corner,) = bend_curve.sharp_corners(goal, BENDER_RADIUS)
    assert f"at {corner.at * 1e3:.1f} mm (point {corner.index}) by 18" in why  # its place along the goal: 5x mm
    stretch = re.search(r"from ([\d.]+) mm \(point (\d+)\) to ([\d.]+) mm \(point (\d+)\)", why)
    start, end = float(stretch[1]) * 1e-3, float(stretch[3]) * 1e-3
    assert start < corner.at + BENDER_RADIUS and end > 0.06  # the stretch missed: from about the hook on
    assert np.linalg.norm(np.diff(goal[: int(stretch[2]) + 1], axis=0), axis=1).sum() == pytest.approx(start, abs=2e-4)
    assert bend_parameters.misfit(goal, fine, 10 * fine.rmse) == ""  # within a looser limit
    _, gentle = bend_parameters.parameterize(hook(0.015), BENDER_RADIUS)
    assert bend_parameters.misfit(hook(0.015), gentle, 1.5e-3) == ""


def test_a_first_corner_whose_arc_is_longer_than_the_straight_before_it_starts_the_wire_on_the_arc():
    pivots = np.array([[0, 0, 0], [0.002, 0, 0], [0.002, 0.05, 0]])  # 2 mm, then a right angle: its arc needs 9.2
    bending = bend_parameters.arcs_through(pivots, BENDER_RADIUS)
    assert bending.bends[0].position == 0.0 and bending.bends[0].angle == pytest.approx(np.pi / 2)
    assert bending.shape().length == pytest.approx(bending.length)  # a wire, not a bend off its start
    i = np.arange(9)  # a zig-zag whose Douglas–Peucker start has such a first corner (it raised before)
    zig = np.column_stack([-0.01 * (i % 2), 0.005 * i, 0.01 * (i % 2 == 0) * (i > 0) * (1 - 2 * (i % 4 == 2))])
    _, fine = bend_parameters.parameterize(bend_parameters.resample(zig, 1e-4), BENDER_RADIUS, start=1e-3)
    assert all(0.0 <= b.position < fine.bending.length for b in fine.bending.bends)
