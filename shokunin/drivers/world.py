"""The simulation's true world: where the objects really are, and what the hand really holds.

Planners are given a scene; the simulated drivers keep this truth, built from the same scene
(the ``scene`` faults, still to come, will make the two differ). A held object's true pose is
the hand's pose times its true in-hand pose, fixed when the gripper closed on it.
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin

from ..scene import Scene


class TrueWorld:
    """True poses of the scene's pens, and the one held, if any. Thread-safe."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.lock = threading.Lock()
        self.poses = {pen.name: pen.pose for pen in scene.pens}
        self.held: str | None = None
        self.in_hand: pin.SE3 | None = None  # tcp_T_object of the held object

    def pose(self, name: str, tcp: pin.SE3) -> pin.SE3:
        """The true world pose of pen ``name``, given the hand's current tcp pose."""
        with self.lock:
            return tcp * self.in_hand if name == self.held else self.poses[name]

    def grasp(self, tcp: pin.SE3, max_opening: float, pad_depth: float) -> tuple[str, float] | None:
        """Close on the pen between the fingers, if one is: it becomes held at its true in-hand
        pose. Returns its name and the width the fingers stop at."""
        with self.lock:
            for pen in self.scene.pens:
                if pen.name == self.held:
                    continue
                pose = self.poses[pen.name]
                local = tcp.actInv(pose)  # the pen in the tcp frame
                axis, tip = local.rotation[:, 2], local.translation
                t = np.clip(-tip @ axis, pen.tip_length, pen.length)  # nearest body point to the tcp
                nearest = tip + t * axis
                between = abs(nearest[1]) < max_opening / 2 and abs(nearest[2]) < pad_depth and abs(nearest[0]) < 0.02
                across = abs(axis[1]) < 0.5  # the body lies across the closing direction
                if between and across:
                    self.held, self.in_hand = pen.name, local
                    return pen.name, 2 * pen.radius
            return None

    def release(self, tcp: pin.SE3) -> str | None:
        """Let go: the held pen stays where the hand left it."""
        with self.lock:
            name = self.held
            if name is not None:
                self.poses[name] = tcp * self.in_hand
            self.held, self.in_hand = None, None
            return name
