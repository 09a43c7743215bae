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
OUTLIER = 5e-4  # m: the axis fit's soft limit: a point further off its cylinder counts less and less


def seen_stretch(
    cloud: np.ndarray, near: np.ndarray, other: np.ndarray, camera: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, float] | None:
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
        moved = seating(axis[:2], near).inverse()
        near, other = transformed(near, moved), transformed(other, moved)
    return axis


def seen_axis(cloud: np.ndarray, camera: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The axis of a straight stretch of wire from its points seen by a camera at ``camera``
    (world): the line whose cylinder of the wire's ``radius`` fits them best (least squares, each
    point's weight falling off past OUTLIER: points of the hand or the rollers among them count
    little), as a point on it, its direction and the RMS of the points within 3 OUTLIER (m); None
    when fewer than SEAT_POINTS. The points lie on the half the camera sees, so their own line
    runs about a radius nearer the camera than the axis, where the fit starts from."""
    from scipy.optimize import least_squares

    if len(cloud) < SEAT_POINTS:
        return None
    centre = cloud.mean(axis=0)
    direction = np.linalg.svd(cloud - centre, full_matrices=False)[2][0]
    away = centre - camera
    away -= (away @ direction) * direction
    start = centre + radius * away / np.linalg.norm(away)
    across = np.linalg.svd(np.eye(3) - np.outer(direction, direction))[0][:, :2]  # two axes across the line

    def line(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        axis = direction + across @ x[2:]
        return start + across @ x[:2], axis / np.linalg.norm(axis)

    def residuals(x: np.ndarray) -> np.ndarray:
        point, axis = line(x)
        offsets = cloud - point
        return np.linalg.norm(offsets - np.outer(offsets @ axis, axis), axis=1) - radius

    fit = least_squares(residuals, np.zeros(4), loss="soft_l1", f_scale=OUTLIER)
    point, axis = line(fit.x)
    inliers = fit.fun[np.abs(fit.fun) < 3 * OUTLIER]
    return point, axis, float(np.sqrt(np.mean(inliers**2))) if len(inliers) else np.inf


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
