"""Seating the wire from what the camera sees (shokunin.skills.bend.wire_points): the axis of a
straight stretch fitted to the half of its surface a camera sees, hand and roller points among
them, and the motion that carries it onto where the plan has it."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.bend.wire_points import SEAT_POINTS, seating, seen_axis, seen_stretch

RADIUS = 0.00145
CAMERA = np.array([0.0, 0.0, 0.8])


def surface_seen(point, direction, length=0.08, count=400, seed=0, noise=1e-4, band=np.pi / 3):
    """Points on the band of a wire's surface (axis through ``point`` along ``direction``) that
    faces CAMERA, within ``band`` of it, with Gaussian noise."""
    rng = np.random.default_rng(seed)
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    t = rng.uniform(-length / 2, length / 2, count)
    centres = np.asarray(point) + np.outer(t, direction)
    up = CAMERA - centres
    up -= np.outer(up @ direction, direction)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    side = np.cross(direction, up)
    angle = rng.uniform(-band, band, count)
    normals = np.cos(angle)[:, None] * up + np.sin(angle)[:, None] * side
    return centres + RADIUS * normals + rng.normal(0.0, noise, (count, 3))


def line_error(found, point, direction):
    """How far (m) the found axis passes from ``point``, and how far (rad) it turns from ``direction``."""
    at, axis = found
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    offset = np.asarray(point) - at
    distance = np.linalg.norm(offset - (offset @ axis) * axis)
    return distance, np.arccos(min(1.0, abs(axis @ direction)))


@pytest.mark.parametrize("band", [np.radians(60.0), np.radians(10.0)])
def test_the_axis_lies_a_radius_behind_the_band_seen_not_on_it(band):
    """However wide the band of the surface the camera sees, as a shiny wire shows a narrow one."""
    point, direction = np.array([0.26, 0.25, 0.12]), np.array([0.02, 1.0, 0.05])
    cloud = surface_seen(point, direction, band=band, noise=5e-5)
    distance, turn = line_error(seen_axis(cloud, CAMERA, RADIUS), point, direction)
    assert distance < 1e-4 and turn < np.radians(0.2)
    unit = direction / np.linalg.norm(direction)
    naive = (cloud.mean(axis=0), unit)  # the points' own line runs most of a radius nearer the camera
    assert line_error(naive, point, direction)[0] > 8e-4


def test_a_band_one_pixel_across_is_not_taken_for_a_wire_turned_aside():
    """Every point on the one line of the surface that faces the camera, as a camera sees a thin
    shiny wire, with depth noise: a cylinder fitted freely to them put the axis 1.4 mm to the
    side; the axis lies a radius behind them."""
    point, along = np.array([0.26, 0.25, 0.12]), np.array([0.0, 1.0, 0.0])
    facing = (CAMERA - point) - ((CAMERA - point) @ along) * along
    facing /= np.linalg.norm(facing)
    rng = np.random.default_rng(2)
    t, depth = rng.uniform(-0.04, 0.04, 120), rng.normal(0.0, 2e-4, 120)
    cloud = point + np.outer(t, along) + np.outer(RADIUS + depth, facing)
    distance, _ = line_error(seen_axis(cloud, CAMERA, RADIUS), point, along)
    assert distance < 1e-4


def test_points_of_the_hand_or_a_roller_among_the_wires_barely_move_its_axis():
    point, direction = np.array([0.26, 0.25, 0.12]), np.array([0.0, 1.0, 0.1])
    rng = np.random.default_rng(1)
    strays = point + rng.uniform(-0.012, 0.012, (25, 3))  # a tenth as many again, anywhere near
    cloud = np.vstack([surface_seen(point, direction, count=250), strays])
    distance, turn = line_error(seen_axis(cloud, CAMERA, RADIUS), point, direction)
    assert distance < 3e-4 and turn < np.radians(0.5)


def test_too_few_points_are_not_an_axis():
    assert seen_axis(surface_seen(np.zeros(3), [0, 1, 0], count=SEAT_POINTS - 1), CAMERA, RADIUS) is None


def test_a_stretch_seen_further_off_than_the_reach_at_one_end_is_found_whole():
    """Expected flat along y; seen turned 6° up about a point 60 mm before it, so its far end lies
    17 mm above where it is looked for: the first fit sees its near part, the next ones all."""
    expected = np.column_stack([np.zeros(90), np.linspace(0.2, 0.29, 90), np.full(90, 0.12)])
    turned = pin.SE3(pin.utils.rotate("x", np.radians(6.0)), np.zeros(3))
    pivot = np.array([0.0, 0.14, 0.12])
    seen_points = [turned.act(p - pivot) + pivot for p in expected]
    seen_line = (seen_points[0], seen_points[-1] - seen_points[0])
    cloud = surface_seen(np.mean(seen_points, axis=0), seen_line[1], length=0.09, count=500)
    found = seen_stretch(cloud, expected, expected[:1] - [0, 0.1, 0], CAMERA, RADIUS)
    distance, turn = line_error(found, seen_points[45], seen_line[1])
    assert distance < 1.5e-4 and abs(turn) < np.radians(0.3)


@pytest.mark.parametrize("flip", [False, True])
def test_seating_carries_the_seen_axis_onto_the_goal_and_turns_it_no_more_than_it_is_off(flip):
    goal = np.column_stack([np.full(50, 0.26), np.linspace(0.2, 0.3, 50), np.full(50, 0.12)])
    off = pin.SE3(
        pin.utils.rotate("z", np.radians(4.0)) @ pin.utils.rotate("x", np.radians(-3.0)),
        np.array([0.002, -0.03, 0.006]),
    )
    seen_goal = np.array([off.act(p) for p in goal])
    direction = seen_goal[-1] - seen_goal[0]
    correction = seating((seen_goal[10], -direction if flip else direction), goal)
    moved = np.array([correction.act(p) for p in seen_goal])
    along = (goal[-1] - goal[0]) / np.linalg.norm(goal[-1] - goal[0])
    offsets = moved - goal[0]
    assert np.abs(offsets - np.outer(offsets @ along, along)).max() < 1e-9  # on the goal's line
    assert np.isclose(np.linalg.norm(pin.log3(correction.rotation)), np.radians(5.0), atol=np.radians(0.05))


def test_no_stretch_between_two_arcs_is_not_seen():
    cloud = surface_seen(np.array([0.26, 0.25, 0.12]), [0.0, 1.0, 0.0])
    assert seen_stretch(cloud, np.empty((0, 3)), cloud[:10], CAMERA, RADIUS) is None
