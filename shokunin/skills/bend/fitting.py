"""Fitting models to a bend cell's captures (thesis §5.5): the bending machine's model to the
points about its place (where it really stands), and the goal's shape to the bent wire (the
thesis's final RMSE), both by point-to-point ICP, coarse to fine
(:func:`~shokunin.skills.geometry.registration.icp`).

Clouds are n × 3 arrays in metres; poses are ``pin.SE3``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.skills.bend.bender import BODY_HALF, PILLAR_HEIGHT, Bender
from shokunin.skills.geometry.registration import icp, point_cloud
from shokunin.skills.geometry.transforms import pose_from_matrix, transformed

pin = lazy.load("pinocchio")

SEGMENT_REACH = 0.1  # m: the machine's points lie within this of its nominal frame (sideways)
MACHINE_ICP = (0.01, 0.004, 0.002)  # m: coarse to fine correspondence distances, fitting the machine's model
MODEL_STEP = 0.002  # m between the machine model's points
SHAPE_ICP = (0.02, 0.01, 0.005, 0.003)  # m: coarse to fine correspondence distances, fitting the goal to the wire
MATCHED = 0.003  # m: a goal point this near the wire after the fit is matched


@dataclass(frozen=True)
class MachineFit:
    """The machine's model fitted to a capture: where it stands in the frame it was sought in."""

    pose: pin.SE3  # frame_T_machine: the model's fitted pose
    fitness: float  # the share of the model's points that found the capture
    rmse: float  # m: the RMSE of those that did
    near: int  # the capture's points about the machine's place, fitted


def fit_machine(cloud: np.ndarray, wire_radius: float) -> MachineFit:
    """The machine's model (:func:`machine_model`) fitted by ICP, from the identity, to the points
    of ``cloud`` (the machine's frame as the scene has it) about its place: within SEGMENT_REACH
    sideways, from 1 cm below its plate to 5 cm above."""
    near = (np.abs(cloud[:, :2]).max(axis=1) < SEGMENT_REACH) & (cloud[:, 2] > -0.01) & (cloud[:, 2] < 0.05)
    result = icp(point_cloud(machine_model(wire_radius)), point_cloud(cloud[near]), MACHINE_ICP)
    return MachineFit(pose_from_matrix(result.transformation), result.fitness, result.inlier_rmse, int(near.sum()))


def machine_model(wire_radius: float) -> np.ndarray:
    """Points on what the camera above sees of the machine (machine frame): its top plate outside
    the rollers, and the rollers' tops and sides, the bending roller at its zero."""
    grid = np.arange(-BODY_HALF, BODY_HALF + 1e-9, MODEL_STEP)
    x, y = np.meshgrid(grid, grid)
    plate = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    rollers = Bender(wire_radius).rollers(0.0).values()
    for centre, radius in rollers:
        plate = plate[np.linalg.norm(plate[:, :2] - centre, axis=1) > radius]
    parts = [plate]
    for centre, radius in rollers:
        r = np.arange(0.0, radius, MODEL_STEP)
        angles = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
        rings = [(centre + ri * np.column_stack([np.cos(angles), np.sin(angles)])) for ri in r]
        top = np.vstack(rings)
        parts.append(np.column_stack([top, np.full(len(top), PILLAR_HEIGHT)]))
        heights = np.arange(0.0, PILLAR_HEIGHT, MODEL_STEP)
        side = centre + radius * np.column_stack([np.cos(angles), np.sin(angles)])
        parts.append(np.column_stack([np.tile(side, (len(heights), 1)), np.repeat(heights, len(side))]))
    return np.vstack(parts)


def fit_rmse(goal: np.ndarray, points: np.ndarray, start: pin.SE3) -> tuple[float, float, pin.SE3]:
    """The goal (its frame) fitted to ``points`` (world) by point-to-point ICP from ``start``,
    coarse to fine: the RMSE (m) of every goal point's distance to the nearest of ``points`` (a
    stretch bent wrong, or not seen, counts in full), the share within MATCHED, and the goal's
    fitted pose."""
    from scipy.spatial import cKDTree

    if len(points) < 10:
        raise RuntimeError(f"{len(points)} points of the wire seen: too few to fit the goal to")
    fitted = pose_from_matrix(icp(point_cloud(goal), point_cloud(points), SHAPE_ICP, start.homogeneous).transformation)
    distance = cKDTree(points).query(transformed(goal, fitted))[0]
    return float(np.sqrt(np.mean(distance**2))), float(np.mean(distance <= MATCHED)), fitted
