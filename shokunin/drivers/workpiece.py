"""A scan cell's workpiece: which part, where it really is, and the configuration the arm starts
at. Handed to the robot (the scene's ``held``, the NBC cell): the grasp it is really held at, the
arm holding it under the camera. Placed (``placed``, the NBV cell, the camera on the hand): its
pose, turned at random about its centre, the arm's camera looking at it from a random direction.

The grasp is the nominal one by an end (:func:`~shokunin.skills.scan.plates.end_grasp`) moved by a
seeded random error — 5–20 mm in from the end, turned up to 20° about the tool axis and 10° about
the fingers' — so a tree that assumed it would register its views wrong: a scan tree registers in
the hand's frame and never needs it. The truth (its ground-truth points in the hand's frame) is
the simulation's, for the result's coverage only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    in_hand: pin.SE3 | None  # tcp_T_part, the true grasp; None when placed
    pose: pin.SE3 | None  # world_T_part when placed; None when held
    q0: np.ndarray  # rad: the arm's configuration at the start
    truth: np.ndarray  # (n, 3) m: the ground truth, in the hand's (tcp) frame at the start when held, else the world
    thickness: float  # m: a thin plate's h (its ground truth is its mid-surface), 0 for a solid


def hand_over(scene: Scene, robot, seed: int) -> Workpiece:
    """The scene's held part, grasped by one end at a grasp drawn from ``seed``, the arm holding
    its centre at the scene's ``at`` at a random turn, collision-free and in the camera's view."""
    from shokunin.skills.motion.collision import mesh as collision_mesh
    from shokunin.skills.scan import plates
    from shokunin.skills.scan.nbv import HeldPlate

    held = scene.part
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
    centre = part.ground_truth.mean(axis=0)
    q0 = HeldPlate(robot, scene.camera, in_hand, world).handed_over(centre, held.at, rng, (vertices, triangles))
    truth = transformed(part.ground_truth, in_hand)
    material = MATERIALS[held.material] if held.material else None
    return Workpiece(held.name, (vertices, triangles), material, in_hand, None, q0, truth, part.thickness)


def settled(workpiece: Workpiece, in_hand: pin.SE3) -> Workpiece:
    """The held ``workpiece`` as it truly sits once the fingers closed on it at ``in_hand``
    (tcp_T_part): a physics engine's grip (MuJoCo's pads square a plate turned in the grasp between
    them) settles it off the grasp it was handed over at; its ground truth, in the hand's frame,
    moves with it."""
    moved = in_hand * workpiece.in_hand.inverse()
    return replace(workpiece, in_hand=in_hand, truth=transformed(workpiece.truth, moved))


def place(scene: Scene, robot, seed: int) -> Workpiece:
    """The scene's placed part, its centre at the scene's ``at``, turned at random (from
    ``seed``); the arm at a collision-free configuration whose camera (on the hand) looks at it
    from a random direction above, CAMERA_DISTANCE away."""
    from shokunin.skills.geometry.camera import look_at
    from shokunin.skills.geometry.transforms import unit
    from shokunin.skills.motion.collision import mesh as collision_mesh
    from shokunin.skills.motion.kinematics import solve_ik
    from shokunin.skills.scan import plates

    placed = scene.part
    part = plates.part(placed.part, placed.scale)
    rng = np.random.default_rng((int(seed), 4))
    turn = pin.exp3(unit(rng.normal(size=3)) * rng.uniform(0.0, np.pi))
    pose = pin.SE3(turn, placed.at - turn @ part.ground_truth.mean(axis=0))
    vertices, triangles = np.asarray(part.mesh.vertices), np.asarray(part.mesh.triangles)
    world = collision_world(scene, robot)
    world.add(placed.name, collision_mesh(vertices, triangles), pose)
    tcp_T_camera = scene.camera.pose
    for _ in range(100):
        direction = unit(rng.normal(size=3) * [1.0, 1.0, 0.5] + [0.0, 0.0, 0.8])  # from above, mostly
        camera = look_at(placed.at + plates.CAMERA_DISTANCE * direction, placed.at)
        ik = solve_ik(robot, camera * tcp_T_camera.inverse(), robot.home, world=world, rng=rng)
        if ik.success:
            material = MATERIALS[placed.material] if placed.material else None
            truth = transformed(part.ground_truth, pose)
            return Workpiece(placed.name, (vertices, triangles), material, None, pose, ik.q, truth, part.thickness)
    raise RuntimeError("no configuration found whose camera sees the placed part")
