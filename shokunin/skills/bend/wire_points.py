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
