"""Collision checking of a robot, its held objects and the scene, on Pinocchio + coal.

One ``pin.GeometryModel`` holds four kinds of geometry: the arm's links, the gripper, objects held
by the hand (they move with it) and the scene (fixed). Which pairs are checked follows from the
kinds, never from a hand-kept list:

- arm–arm: the URDF's pairs minus the SRDF's disabled ones (links that touch by design);
- gripper/held–arm: every pair, minus those in collision in almost every random configuration
  (parts that are adjacent by construction, found once by sampling as MoveIt's setup does);
- scene–arm/gripper/held: every pair, except scene against geometry fixed to the world (the arm's
  base stands on the table); held objects never against the gripper holding them;
- pairs named in :meth:`CollisionWorld.allow` (a pen tip drawing on a surface) are not checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shokunin import lazy
from shokunin.skills.motion.robot import Robot

coal = lazy.load("coal")
pin = lazy.load("pinocchio")

ARM, GRIPPER, HELD, SCENE = "arm", "gripper", "held", "scene"
ADJACENT_SAMPLES = 64
ADJACENT_FRACTION = 0.95  # a pair colliding in this share of random samples is adjacent, not a collision
BATCH_THREADS = 1  # threads a batch is checked on: a second only contends with the planner on two cores


@dataclass(frozen=True)
class Contact:
    """Two geometries in collision (or, from :meth:`CollisionWorld.distance`, the closest pair)."""

    first: str
    second: str

    def __str__(self) -> str:
        return f"{self.first} touches {self.second}"


def box(size) -> coal.Box:
    """A box of ``size`` (x, y, z) m, centred on its frame."""
    return coal.Box(*map(float, size))


def cylinder(radius: float, length: float) -> coal.Cylinder:
    """A cylinder along z, centred on its frame."""
    return coal.Cylinder(float(radius), float(length))


def sphere(radius: float) -> coal.Sphere:
    return coal.Sphere(float(radius))


def mesh(vertices: np.ndarray, triangles: np.ndarray) -> coal.BVHModelOBBRSS:
    """A triangle mesh (vertices in m, N × 3; triangles as vertex indices, M × 3)."""
    model = coal.BVHModelOBBRSS()
    model.beginModel(len(triangles), len(vertices))
    model.addVertices(np.asarray(vertices, dtype=float))
    model.addTriangles(np.asarray(triangles, dtype=np.int64))
    model.endModel()
    return model


def mesh_file(path: str | Path, scale: float = 1.0) -> coal.BVHModelOBBRSS:
    """A mesh from an STL/OBJ/DAE file; ``scale`` converts its units to metres (0.001 for mm)."""
    return coal.MeshLoader().load(str(path), np.full(3, float(scale)))


class CollisionWorld:
    """The robot, what it holds and the scene; boolean checks and distances for a configuration."""

    def __init__(self, robot: Robot, seed: int = 0):
        self.robot = robot
        self.geometry = robot.geometry.copy()
        self.kinds = {
            g.name: GRIPPER if g.name in robot.gripper_geometry else ARM for g in self.geometry.geometryObjects
        }
        self.arm_pairs = {tuple(sorted(p)) for p in _pair_names(robot.geometry)}
        self.allowed: set[tuple[str, str]] = set()
        self.adjacent: set[tuple[str, str]] = set()
        self.shape_offsets: dict[str, pin.SE3] = {}  # held object -> where its shape sits in its frame
        self._half_opening = robot.opening / 2
        self.rng = np.random.default_rng(seed)
        self._rebuild()
        self._find_adjacent([n for n, k in self.kinds.items() if k == GRIPPER])

    # -- building the world -------------------------------------------------------------------

    def add(self, name: str, shape, pose: pin.SE3) -> None:
        """Add a fixed scene object at ``pose`` (world frame)."""
        self._add(name, SCENE, shape, 0, 0, pose)

    def attach(self, name: str, shape, tcp_T_object: pin.SE3, object_T_shape: pin.SE3 | None = None) -> None:
        """Hold an object in the hand: it moves with the tool and collides with arm and scene.

        ``object_T_shape`` places the shape in the object's frame (a pen's frame is at its tip,
        its cylinder centred half a length up the body).
        """
        self.shape_offsets[name] = object_T_shape if object_T_shape is not None else pin.SE3.Identity()
        placement = self._in_tool_joint(tcp_T_object * self.shape_offsets[name])
        self._add(name, HELD, shape, self.robot.tool_joint, self.robot.frames["tcp"], placement)

    def regrasp(self, name: str, tcp_T_object: pin.SE3) -> None:
        """Move a held object to another place in the hand (another grasp), without rebuilding."""
        if self.kinds.get(name) != HELD:
            raise KeyError(f"{name!r} is not held")
        placement = self._in_tool_joint(tcp_T_object * self.shape_offsets[name])
        self.geometry.geometryObjects[self.geometry.getGeometryId(name)].placement = placement
        self._pool = None

    def set_opening(self, opening: float) -> None:
        """Move the fingers to a jaw opening (m), e.g. the width of what the hand holds."""
        gripper = self.robot.gripper
        half = min(max(opening, 0.0), gripper.max_opening) / 2
        if half == self._half_opening:
            return
        self._half_opening = half
        self._pool = None
        flange = self.robot.model.frames[self.robot.flange_frame].placement
        for side, name in ((1.0, "hande_finger_left"), (-1.0, "hande_finger_right")):
            centre = np.array([0.0, side * (half + gripper.finger[1] / 2), gripper.body[2] + gripper.finger[2] / 2])
            self.geometry.geometryObjects[self.geometry.getGeometryId(name)].placement = flange * pin.SE3(
                np.eye(3), centre
            )

    def _in_tool_joint(self, tcp_T_object: pin.SE3) -> pin.SE3:
        return self.robot.model.frames[self.robot.frames["tcp"]].placement * tcp_T_object

    def remove(self, name: str) -> None:
        """Take a scene object away, or let go of a held one."""
        if self.kinds.get(name) not in (SCENE, HELD):
            raise KeyError(f"{name!r} is not a scene object or a held object")
        self.geometry.removeGeometryObject(name)
        del self.kinds[name]
        self.shape_offsets.pop(name, None)
        self._rebuild()

    def allow(self, first: str, second: str) -> None:
        """Let two geometries touch (e.g. a pen tip on the surface it draws on)."""
        for name in (first, second):
            if name not in self.kinds:
                raise KeyError(f"no geometry named {name!r}")
        self.allowed.add(tuple(sorted((first, second))))
        self._rebuild()

    def _add(self, name: str, kind: str, shape, joint: int, frame: int, placement: pin.SE3) -> None:
        if name in self.kinds:
            raise ValueError(f"a geometry named {name!r} exists already")
        self.geometry.addGeometryObject(pin.GeometryObject(name, joint, frame, placement, shape))
        self.kinds[name] = kind
        self._rebuild()

    def _joint(self, name: str) -> int:
        return self.geometry.geometryObjects[self.geometry.getGeometryId(name)].parentJoint

    def _checked(self, a: str, b: str) -> bool:
        ka, kb = self.kinds[a], self.kinds[b]
        pair = tuple(sorted((a, b)))
        if pair in self.allowed or pair in self.adjacent or self._joint(a) == self._joint(b):
            return False  # allowed, adjacent by construction, or rigidly fixed to each other
        kinds = {ka, kb}
        if kinds == {ARM}:
            return pair in self.arm_pairs
        if SCENE in kinds:
            return kinds != {SCENE}  # moving geometry against the scene (both fixed: same joint 0)
        return kinds in ({GRIPPER, ARM}, {HELD, ARM})

    def _rebuild(self) -> None:
        self.geometry.removeAllCollisionPairs()
        names = [g.name for g in self.geometry.geometryObjects]
        for i, a in enumerate(names):
            for j in range(i + 1, len(names)):
                if self._checked(a, names[j]):
                    self.geometry.addCollisionPair(pin.CollisionPair(i, j))
        self.data = self.robot.model.createData()
        self.geometry_data = pin.GeometryData(self.geometry)
        # A bounding-volume tree skips the pairs whose boxes are apart: 2-3x faster than all pairs.
        self.broadphase = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(
            self.robot.model, self.geometry, self.geometry_data
        )
        self._pool = None  # the batch checks' copies of the world, made again when next needed

    def _find_adjacent(self, names: list[str]) -> None:
        """Disable pairs of these geometries with arm links that collide in almost every sample."""
        candidates = [
            i
            for i, p in enumerate(self.geometry.collisionPairs)
            if self._pair(p)[0] in names or self._pair(p)[1] in names
        ]
        if not candidates:
            return
        hits = np.zeros(len(candidates))
        for _ in range(ADJACENT_SAMPLES):
            q = self.robot.random_configuration(self.rng)
            pin.computeCollisions(self.robot.model, self.data, self.geometry, self.geometry_data, q, False)
            hits += [self.geometry_data.collisionResults[i].isCollision() for i in candidates]
        for index, count in zip(candidates, hits):
            if count >= ADJACENT_FRACTION * ADJACENT_SAMPLES:
                self.adjacent.add(tuple(sorted(self._pair(self.geometry.collisionPairs[index]))))
        self._rebuild()

    def _pair(self, pair: pin.CollisionPair) -> tuple[str, str]:
        objects = self.geometry.geometryObjects
        return objects[pair.first].name, objects[pair.second].name

    # -- queries ------------------------------------------------------------------------------

    def collision(self, q: np.ndarray) -> Contact | None:
        """The first colliding pair at ``q``, or None when the configuration is collision-free."""
        if not self.in_collision(q) or not pin.computeCollisions(
            self.robot.model, self.data, self.geometry, self.geometry_data, q, True
        ):
            return None
        for index, result in enumerate(self.geometry_data.collisionResults):
            if result.isCollision():
                return Contact(*self._pair(self.geometry.collisionPairs[index]))
        return None  # pragma: no cover - computeCollisions said there was one

    def in_collision(self, q: np.ndarray) -> bool:
        return bool(pin.computeCollisions(self.robot.model, self.data, self.broadphase, q, True))

    def in_collision_batch(self, qs: np.ndarray) -> np.ndarray:
        """Whether each of ``qs`` (k × nq) collides: one call into pinocchio for them all, on
        BATCH_THREADS threads (thousands of states, each a Python call otherwise). The same
        answers as :meth:`in_collision`."""
        return self._batch(qs, stop_at_first=False)

    def any_in_collision(self, qs: np.ndarray) -> bool:
        """Whether any of ``qs`` collides, checked in their order in one call that stops at the
        first that does (an edge of a plan: put the likeliest to collide first)."""
        return bool(self._batch(qs, stop_at_first=True).any())

    def _batch(self, qs: np.ndarray, stop_at_first: bool) -> np.ndarray:
        qs = np.asarray(qs, dtype=float).reshape(-1, self.robot.nq)
        if not len(qs):
            return np.zeros(0, dtype=bool)
        if self._pool is None:  # copies of the world as it is now: made again after it changes
            self._pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
                self.robot.model, self.geometry, BATCH_THREADS
            )
        found = pin.computeCollisionsInParallel(BATCH_THREADS, self._pool, np.asfortranarray(qs.T), True, stop_at_first)
        return np.asarray(found, dtype=bool)

    def distance(self, q: np.ndarray, scene_only: bool = False) -> tuple[float, Contact]:
        """Smallest distance between checked pairs at ``q`` (m; negative when penetrating).

        ``scene_only`` measures only against the scene (clearance from obstacles), which is far
        cheaper than the arm's mesh-to-mesh self distances.
        """
        pin.updateGeometryPlacements(self.robot.model, self.data, self.geometry, self.geometry_data, q)
        best, closest = np.inf, None
        for index, pair in enumerate(self.geometry.collisionPairs):
            names = self._pair(pair)
            if scene_only and SCENE not in (self.kinds[names[0]], self.kinds[names[1]]):
                continue
            d = pin.computeDistance(self.geometry, self.geometry_data, index).min_distance
            if d < best:
                best, closest = d, Contact(*names)
        if closest is None:
            raise ValueError("no pairs to measure (add scene objects first)" if scene_only else "no pairs to measure")
        return float(best), closest

    def checked_pairs(self) -> list[tuple[str, str]]:
        return [self._pair(p) for p in self.geometry.collisionPairs]


def _pair_names(geometry: pin.GeometryModel) -> list[tuple[str, str]]:
    objects = geometry.geometryObjects
    return [(objects[p.first].name, objects[p.second].name) for p in geometry.collisionPairs]
