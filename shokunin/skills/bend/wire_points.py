"""The wire's points of a bend cell's capture: those near where the wire should lie, less those
on the machine's rollers and its top plate (thesis §5.5: the springback measured, the final
shape fitted).

Clouds are n × 3 arrays in metres, world frame; ``machine`` is world_T_machine (``pin.SE3``).
"""

from __future__ import annotations

import numpy as np

from shokunin import lazy
from shokunin.skills.bend.bender import PILLAR_HEIGHT, Bender
from shokunin.skills.geometry.transforms import transformed

pin = lazy.load("pinocchio")

ROLLER_CLEARANCE = 0.002  # m: a cloud point this near a roller is the roller's
PLATE_CLEARANCE = 0.01  # m: ... and this near the machine's top plate, the plate's
WIRE_REACH = 0.015  # m: a cloud point this far from the wire's primitive is not the wire


def off_machine(
    cloud: np.ndarray,
    bender: Bender,
    machine: pin.SE3,
    roller: float,
    near: np.ndarray,
    other: np.ndarray | None = None,
) -> np.ndarray:
    """The capture's points within WIRE_REACH of ``near`` (the wire's primitive) and nearer it
    than the ``other`` parts of the wire, less those on the machine's rollers (the bending
    roller at ``roller`` rad) and its top plate."""
    return off_rollers(near_wire(cloud, near, other), bender, machine, roller)


def near_wire(cloud: np.ndarray, near: np.ndarray, other: np.ndarray | None = None) -> np.ndarray:
    """The capture's points within WIRE_REACH of ``near`` and nearer it than ``other``."""
    from scipy.spatial import cKDTree

    distance = cKDTree(near).query(cloud)[0]
    keep = distance < WIRE_REACH
    if other is not None and len(other):
        keep &= distance < cKDTree(other).query(cloud)[0]
    return cloud[keep]


def off_rollers(cloud: np.ndarray, bender: Bender, machine: pin.SE3, roller: float) -> np.ndarray:
    """The capture's points less those on the machine's rollers (the bending roller at
    ``roller`` rad) and its top plate."""
    local = transformed(cloud, machine.inverse())
    keep = local[:, 2] > PLATE_CLEARANCE
    band = local[:, 2] < PILLAR_HEIGHT + ROLLER_CLEARANCE
    for centre, radius in bender.rollers(roller).values():
        keep &= ~(band & (np.linalg.norm(local[:, :2] - centre, axis=1) < radius + ROLLER_CLEARANCE))
    return cloud[keep]


SEAT_POINTS = 30  # a stretch seen by fewer points is not seen well enough to seat the wire by
SEAT_ROUNDS = 3  # the stretch is looked for again where it was last seen, this many times in all
LINE_REACH = 0.002  # m: a point further than this from the stretch's line is not the wire (the hand, a roller)


def seen_stretch(
    cloud: np.ndarray, near: np.ndarray, other: np.ndarray, camera: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis of a straight stretch of wire, expected at ``near`` (the rest of the wire at
    ``other``), as the capture ``cloud`` shows it (:func:`seen_axis`): fitted to the points near
    it, then again to those near the wire moved rigidly to where it was seen (a stretch lying
    further off than WIRE_REACH at one end is found whole that way), SEAT_ROUNDS times in all;
    None when it is not seen."""
    axis = None
    for _ in range(SEAT_ROUNDS):
        axis = seen_axis(near_wire(cloud, near, other), camera, radius)
        if axis is None:
            return None
        moved = seating(axis, near).inverse()
        near, other = transformed(near, moved), transformed(other, moved)
    return axis


def seen_axis(cloud: np.ndarray, camera: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis of a straight stretch of wire from its points seen by a camera at ``camera``
    (world), as a point on it and its direction; None when fewer than SEAT_POINTS. The points'
    line (PCA, again without the points further than LINE_REACH from it: the hand's, a
    roller's) is moved away from the camera until the points lie a radius from it, on the least
    squares. The camera sees a band of the wire's
    near side, as wide as the surface turns towards it (a pixel or two on a shiny wire), with the
    band's middle facing the camera; a cylinder fitted freely to so narrow a band could turn any
    way round its axis."""
    from scipy.optimize import minimize_scalar

    if len(cloud) < SEAT_POINTS:
        return None
    kept = cloud
    for _ in range(2):
        centre = kept.mean(axis=0)
        direction = np.linalg.svd(kept - centre, full_matrices=False)[2][0]
        offsets = cloud - centre
        distance = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
        kept = cloud[distance < LINE_REACH]
        if len(kept) < SEAT_POINTS:
            return None
    centre = kept.mean(axis=0)
    away = centre - camera
    away -= (away @ direction) * direction
    away /= np.linalg.norm(away)
    offsets = kept - centre
    across = offsets - np.outer(offsets @ direction, direction)

    def misfit(depth: float) -> float:
        return float(np.sum((np.linalg.norm(across - depth * away, axis=1) - radius) ** 2))

    depth = minimize_scalar(misfit, bounds=(0.0, 2 * radius), method="bounded").x
    return centre + depth * away, direction


def seating(seen: tuple[np.ndarray, np.ndarray], goal: np.ndarray) -> pin.SE3:
    """The rigid motion (world) that carries a wire whose straight stretch has the axis ``seen``
    (a point, a direction) onto ``goal`` (that stretch's axis points where it should lie): turned
    onto the goal's direction about the seen axis's point nearest the goal's middle, which it
    carries there. Along its own axis and about it a straight wire looks the same, so those
    stay as they are."""
    point, direction = seen
    middle = goal.mean(axis=0)
    wanted = goal[-1] - goal[0]
    wanted /= np.linalg.norm(wanted)
    if direction @ wanted < 0:
        direction = -direction
    rotation = pin.Quaternion.FromTwoVectors(direction, wanted).matrix()
    nearest = point + ((middle - point) @ direction) * direction
    return pin.SE3(rotation, middle - rotation @ nearest)
