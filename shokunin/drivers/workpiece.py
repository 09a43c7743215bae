"""The workpiece a person hands to the robot in a scan cell (the scene's ``held``): which part, the
grasp it is really held at and the configuration the arm holds it at under the camera at the start.

The grasp is the nominal one by an end (:func:`~shokunin.skills.scan.plates.end_grasp`) moved by a
seeded random error — 5–20 mm in from the end, turned up to 20° about the tool axis and 10° about
the fingers' — so a tree that assumed it would register its views wrong: a scan tree registers in
the hand's frame and never needs it. The truth (its ground-truth points in the hand's frame) is
the simulation's, for the result's coverage only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.scene import Scene, collision_world
from shokunin.skills.geometry.meshes import Mesh
from shokunin.skills.geometry.scanner import MATERIALS, Material
from shokunin.skills.geometry.transforms import transformed

pin = lazy.load("pinocchio")

GRIP_DEPTH = (0.005, 0.02)  # m in from the part's end
TOOL_TURN = np.radians(20.0)  # rad: the most the true grasp turns about the tool axis ...
FINGER_TURN = np.radians(10.0)  # ... and about the fingers' axis


@dataclass(frozen=True, eq=False)
class Workpiece:
    name: str
    mesh: Mesh  # in the part's frame
    material: Material | None  # None: matte
    in_hand: pin.SE3  # tcp_T_part, the true grasp
    q0: np.ndarray  # rad: the arm's configuration at the start
    truth: np.ndarray  # (n, 3) m: the ground truth, in the hand's (tcp) frame at the start
    thickness: float  # m: a thin plate's h (its ground truth is its mid-surface), 0 for a solid


def hand_over(scene: Scene, robot, seed: int) -> Workpiece:
    """The scene's held part, grasped by one end at a grasp drawn from ``seed``, the arm holding
    its centre at the scene's ``at`` at a random turn, collision-free and in the camera's view."""
    from shokunin.skills.motion.collision import mesh as collision_mesh
    from shokunin.skills.scan import plates
    from shokunin.skills.scan.nbv import HeldPlate

    held = scene.held
    part = plates.part(held.part, held.scale)
    rng = np.random.default_rng((int(seed), 4))
    nominal = plates.end_grasp(part, rng.uniform(*GRIP_DEPTH))
    error = pin.SE3(
        pin.utils.rotate("z", rng.uniform(-TOOL_TURN, TOOL_TURN))
        @ pin.utils.rotate("y", rng.uniform(-FINGER_TURN, FINGER_TURN)),
        np.zeros(3),
    )
    in_hand = error * nominal
    vertices, triangles = np.asarray(part.mesh.vertices), np.asarray(part.mesh.triangles)
    world = collision_world(scene, robot)
    world.attach(held.name, collision_mesh(vertices, triangles), in_hand)
    q0 = HeldPlate(robot, scene.camera, in_hand, world).handed_over(part.ground_truth.mean(axis=0), held.at, rng)
    truth = transformed(part.ground_truth, in_hand)
    material = MATERIALS[held.material] if held.material else None
    return Workpiece(held.name, (vertices, triangles), material, in_hand, q0, truth, part.thickness)
