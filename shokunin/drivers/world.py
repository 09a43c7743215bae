"""The simulation's true world: where the objects really are, and what the hand really holds.

Planners are given a scene; the simulated drivers keep this truth, built from the same scene and
made to differ from it by the ``scene`` faults (a displaced surface or machine, a pen that
settles in the fingers off its planned pose) and, while drawing, by the ``ft`` faults (a gap in
the surface, an unexpected block on it, a pen turning in the fingers). A held object's true pose is the
hand's pose times its true in-hand pose, fixed when the gripper closed on it (a scan cell's
``plate_slip`` fault turns it at a capture). :class:`TrueMeshes` is this world as the camera sees
it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import numpy as np

from shokunin import lazy
from shokunin.faults import Fault, FaultKind, FaultPlan
from shokunin.runtime.errors import LoadError
from shokunin.scene import Scene, SceneObject, Shape, machine_frame
from shokunin.skills.bend.bender import PILLAR_HEIGHT, Bender
from shokunin.skills.geometry.meshes import Mesh, RobotMeshes, cylinder_mesh, pen_mesh, placed, shape_mesh, tube_mesh
from shokunin.skills.geometry.scanner import SHINY_WIRE, Material
from shokunin.skills.geometry.transforms import transformed

pin = lazy.load("pinocchio")

WIRE_RING_EVERY = 4  # the wire's tube has a ring every this many of its samples (2 mm)
GRIP_FRICTION = 30.0  # N: the most the fingers' friction holds a wire against a pull along it


def offset(fault: Fault) -> pin.SE3:
    """The rigid offset a scene fault gives: ``translation`` (m) and ``rpy`` (deg)."""
    return pin.SE3(pin.rpy.rpyToMatrix(*np.radians(fault.params["rpy"])), np.array(fault.params["translation"]))


@dataclass(frozen=True)
class Gap:
    """A section of the true surface the pen cannot touch (a hole, an edge that is not where
    the planners think): no contact within ``radius`` of the line through ``centre`` along the
    surface's ``normal`` there, however deep the pen goes."""

    centre: np.ndarray
    normal: np.ndarray
    radius: float

    def holds(self, point: np.ndarray) -> bool:
        offset = point - self.centre
        return bool(np.linalg.norm(offset - (offset @ self.normal) * self.normal) < self.radius)


class TrueWorld:
    """True poses of the scene's objects and pens, and the one held, if any. Thread-safe."""

    def __init__(self, scene: Scene, faults: FaultPlan | None = None):
        self.scene = scene
        self.lock = threading.Lock()
        self.objects = {obj.name: obj for obj in scene.objects}
        self.poses = {pen.name: pen.pose for pen in scene.pens}
        self.pen_offsets: dict[str, pin.SE3] = {}  # pen -> pen_T_true-pen at its first grasp
        self.held: str | None = None
        self.in_hand: pin.SE3 | None = None  # tcp_T_object of the held object
        self.gaps: list[Gap] = []
        self.blocks: list[SceneObject] = []  # unexpected obstacles on the surface
        self.roller = 0.0  # rad: the bending machine's roller, as its drive turned it
        self.wire = None  # a bend cell's TrueWire (shokunin.drivers.wire)
        self.compliance: tuple[np.ndarray, float] | None = None  # the arm yields along this axis (world) at N/m
        self.yielded = 0.0  # m the arm has yielded along it to the wire's drag
        self.slipped = 0.0  # m the wire has slid in the fingers, pulled by the rollers
        self.drag: np.ndarray | None = None  # N (world): the rollers' pull on the held wire, as the hand bears it
        for fault in faults.of("scene") if faults is not None else []:
            if fault.trigger == "start":  # the others move an object later (the F/T sensor's loop fires them)
                self.apply(fault)

    def apply(self, fault: Fault) -> None:
        """Make the true world differ from the scene by a ``scene`` fault, now (a ``plate_slip``:
        the held workpiece turns ``angle_deg`` in the fingers)."""
        if fault.kind == FaultKind.PLATE_SLIP:
            self.turn_in_hand(np.radians(fault.params["angle_deg"]))
            return
        if fault.kind == FaultKind.PEN_OFFSET:
            names = [fault.params["pen"]] if fault.params["pen"] else list(self.poses)
            unknown = [name for name in names if name not in self.poses]
            if unknown:
                raise LoadError.single(fault.where, f"pen_offset: scene {self.scene.id!r} has no pen {unknown[0]!r}")
            self.pen_offsets.update({name: offset(fault) for name in names})
            return
        role = {FaultKind.SURFACE_OFFSET: "surface", FaultKind.MACHINE_OFFSET: "machine"}[fault.kind]
        target = next((obj for obj in self.objects.values() if obj.role == role), None)
        if target is None:
            raise LoadError.single(
                fault.where, f"{fault.kind}: scene {self.scene.id!r} has no object with role {role!r}"
            )
        # the offset moves the object about its own origin, in world axes
        moved = offset(fault)
        with self.lock:
            pose = pin.SE3(moved.rotation @ target.pose.rotation, target.pose.translation + moved.translation)
            self.objects = {**self.objects, target.name: replace(target, pose=pose)}  # readers keep the dict they took

    @property
    def surface(self) -> SceneObject | None:
        """The drawing surface where it really is."""
        return next((obj for obj in self.objects.values() if obj.role == "surface"), None)

    @property
    def machine(self) -> pin.SE3 | None:
        """The bending machine's frame, where it really is."""
        body = next((obj for obj in self.objects.values() if obj.role == "machine"), None)
        return None if body is None else machine_frame(body)

    def turn_roller(self, angle: float, tcp: pin.SE3) -> None:
        """The bending roller at ``angle`` rad (a step of its drive), with the hand at ``tcp``:
        it bends the held wire where that lies in the machine, pulling it through towards the
        bend. An arm that yields along the die's tangent (``compliance``) follows the pull,
        bearing stiffness × the way it yielded, and stays there once the roller lets go (the wire
        stays where the rollers left it); one that
        holds fast has the wire slide in its fingers, bearing the grip's friction, GRIP_FRICTION."""
        with self.lock:
            self.roller = angle
            if self.wire is None or self.held != self.wire.stock.name:
                return
            held_at = float(self.in_hand.actInv(np.zeros(3))[1])  # the tcp, along the wire
            machine = self.machine
            pulled = self.wire.roll(angle, machine.actInv(tcp * self.in_hand), held_at)
            tangent = machine.rotation[:, 1]
            if self.wire.press is None:  # let go: nothing pulls; a yielding hand stays where the pull left it
                self.drag = None
            elif pulled and self.compliance is not None:
                self.yielded += pulled
                self.drag = tangent * self.compliance[1] * self.yielded
            elif pulled:
                self.in_hand = self.in_hand * pin.SE3(np.eye(3), np.array([0.0, pulled, 0.0]))
                self.slipped += pulled
                self.drag = tangent * GRIP_FRICTION

    def roller_load(self) -> float:
        """N·m the bending roller bears: the held wire's, where it wraps it."""
        with self.lock:
            return self.wire.load if self.wire is not None and self.held == self.wire.stock.name else 0.0

    def hold(self, name: str, in_hand: pin.SE3) -> None:
        """Start with ``name`` in the gripper at ``in_hand`` (tcp_T_object): a workpiece handed over."""
        with self.lock:
            self.held, self.in_hand = name, in_hand
            self.poses.setdefault(name, None)

    def follow(self, poses: dict[str, pin.SE3], held: str | None, in_hand: pin.SE3 | None) -> None:
        """The truth as a physics engine has it now (MuJoCo): where the pens and the workpiece
        are, and what the fingers hold at which in-hand pose."""
        with self.lock:
            self.poses.update(poses)
            self.held, self.in_hand = held, in_hand

    def place(self, name: str, pose: pin.SE3) -> None:
        """Start with ``name`` standing at ``pose`` (world): a placed workpiece."""
        with self.lock:
            self.poses[name] = pose

    def pose(self, name: str, tcp: pin.SE3) -> pin.SE3:
        """The true world pose of pen or workpiece ``name``, given the hand's current tcp pose."""
        with self.lock:
            return tcp * self.in_hand if name == self.held else self.poses[name]

    def grasp(self, tcp: pin.SE3, max_opening: float, pad_depth: float) -> tuple[str, float] | None:
        """Close on the pen between the fingers, if one is: it becomes held at its true in-hand
        pose (where it was, moved by its ``pen_offset`` fault, if any, at its first grasp); or on a
        bend cell's wire. Returns its name and the width the fingers stop at."""
        with self.lock:
            pen = self._between(tcp, max_opening, pad_depth)
            if pen is not None:
                self.held = pen.name
                local = tcp.actInv(self.poses[pen.name])
                self.in_hand = local * self.pen_offsets.pop(pen.name, pin.SE3.Identity())  # once: the first grasp
                return pen.name, 2 * pen.radius
            return self._grasp_wire(tcp, max_opening, pad_depth) if self.wire is not None else None

    def between(self, tcp: pin.SE3, max_opening: float, pad_depth: float) -> tuple[str, float] | None:
        """The pen (or a bend cell's wire) that fingers closing now would close on, and the width
        they stop at (None: on nothing): what a gripper expects before its fingers get there (MuJoCo's)."""
        with self.lock:
            pen = self._between(tcp, max_opening, pad_depth)
            if pen is not None:
                return pen.name, 2 * pen.radius
            if self.wire is not None and self._wire_between(tcp, max_opening, pad_depth) is not None:
                return self.wire.stock.name, self.wire.stock.diameter
            return None

    def _between(self, tcp: pin.SE3, max_opening: float, pad_depth: float):
        """The pen not held whose body lies across the fingers, between the pads (caller holds the lock)."""
        for pen in self.scene.pens:
            if pen.name == self.held:
                continue
            local = tcp.actInv(self.poses[pen.name])  # the pen in the tcp frame
            axis, tip = local.rotation[:, 2], local.translation
            t = np.clip(-tip @ axis, pen.tip_length, pen.length)  # nearest body point to the tcp
            nearest = tip + t * axis
            between = abs(nearest[1]) < max_opening / 2 and abs(nearest[2]) < pad_depth and abs(nearest[0]) < 0.02
            if between and abs(axis[1]) < 0.5:  # the body lies across the closing direction
                return pen
        return None

    def _grasp_wire(self, tcp: pin.SE3, max_opening: float, pad_depth: float) -> tuple[str, float] | None:
        """Close on the wire where it lies between the fingers, across them: held from now on,
        slipped a seeded few millimetres along itself as the fingers closed."""
        local = self._wire_between(tcp, max_opening, pad_depth)
        if local is None:
            return None
        self.held = self.wire.stock.name
        self.in_hand = local * pin.SE3(np.eye(3), np.array([0.0, self.wire.grip_slip(), 0.0]))
        return self.held, self.wire.stock.diameter

    def _wire_between(self, tcp: pin.SE3, max_opening: float, pad_depth: float) -> pin.SE3 | None:
        """tcp_T_wire when the wire lies between the fingers, across them (caller holds the lock)."""
        wire = self.wire
        local = tcp.actInv(self.poses[wire.stock.name])  # the wire's frame in the tcp's
        points = transformed(wire.shape.points, local)
        k = int(np.argmin(np.linalg.norm(points, axis=1)))
        nearest, along = points[k], local.rotation @ wire.shape.frames[k][:, 1]
        between = abs(nearest[1]) < max_opening / 2 and abs(nearest[2]) < pad_depth and abs(nearest[0]) < 0.02
        return local if between and abs(along[1]) < 0.5 else None

    def release(self, tcp: pin.SE3) -> str | None:
        """Let go: the held pen stays where the hand left it."""
        with self.lock:
            name = self.held
            if name is not None:
                self.poses[name] = tcp * self.in_hand
            self.held, self.in_hand = None, None
            return name

    def turn_in_hand(self, angle: float) -> None:
        """The held pen or workpiece turns by ``angle`` (rad) in the fingers, about the axis
        through the pads (the hand-opening direction, tcp y): an in-hand slip."""
        with self.lock:
            if self.in_hand is not None:
                self.in_hand = pin.SE3(pin.utils.rotate("y", angle), np.zeros(3)) * self.in_hand

    def add_gap(self, centre: np.ndarray, normal: np.ndarray, radius: float) -> None:
        with self.lock:
            self.gaps.append(Gap(np.array(centre, dtype=float), np.array(normal, dtype=float), radius))

    def add_block(self, foot: np.ndarray, facing: np.ndarray, up: np.ndarray, height: float) -> None:
        """An unexpected block standing on the surface at ``foot``, its face towards ``facing``
        (a unit vector along the surface): 20 mm deep, 40 mm wide, ``height`` above the surface
        and as deep below it, so a pen pressed into the surface meets it too."""
        across = np.cross(up, facing)
        rotation = np.column_stack([facing, across, up])  # x: the face's normal, z: up from the surface
        depth = 0.02
        centre = foot - facing * depth / 2
        block = SceneObject(
            f"block{len(self.blocks)}",
            Shape("box", {"x": depth, "y": 0.04, "z": 2 * height}),
            pin.SE3(rotation, centre),
        )
        with self.lock:
            self.blocks.append(block)

    def in_gap(self, point: np.ndarray) -> bool:
        with self.lock:
            return any(gap.holds(point) for gap in self.gaps)


class TrueMeshes:
    """The true world as the camera sees it: the meshes of the robot's links, the objects where
    they truly are, the pens (the held one in the hand), a bend cell's rollers (the bending one
    where its drive turned it) and its wire as it really is, and a scan cell's workpiece (the
    scene's ``held``, :mod:`shokunin.drivers.workpiece`)."""

    def __init__(self, world: TrueWorld, robot, workpiece=None):
        self.world, self.robot, self.workpiece = world, robot, workpiece
        self.links = RobotMeshes(robot)
        self.pens = {pen.name: pen_mesh(pen.length, pen.radius, pen.tip_length) for pen in world.scene.pens}
        self.objects = {obj.name: shape_mesh(obj.shape) for obj in world.scene.objects}

    def at(self, q: np.ndarray) -> tuple[list[Mesh], dict[int, Material]]:
        """Every mesh of the true world with the arm at ``q``, in world coordinates, and the
        materials of those that are not matte, by index."""
        world = self.world
        meshes = self.links.at(q)
        meshes += [placed(self.objects[name], obj.pose) for name, obj in world.objects.items()]
        tcp = self.robot.fk(q)
        meshes += [placed(mesh, world.pose(name, tcp)) for name, mesh in self.pens.items()]
        materials = {}
        wire, machine = world.wire, world.machine
        if machine is not None:
            meshes += roller_meshes(wire.bender if wire is not None else Bender(), world.roller, machine)
        if wire is not None:
            materials[len(meshes)] = SHINY_WIRE
            tube = tube_mesh(wire.shape.points, wire.bender.wire_radius, every=WIRE_RING_EVERY)
            meshes.append(placed(tube, world.pose(wire.stock.name, tcp)))
        if self.workpiece is not None:
            if self.workpiece.material is not None:
                materials[len(meshes)] = self.workpiece.material
            meshes.append(placed(self.workpiece.mesh, world.pose(self.workpiece.name, tcp)))
        return meshes, materials


def roller_meshes(bender: Bender, roller: float, machine: pin.SE3) -> list[Mesh]:
    """The bending machine's rollers standing on its plate at ``machine`` (world_T_machine), the
    bending roller at ``roller`` rad."""
    return [
        placed(
            cylinder_mesh(radius, PILLAR_HEIGHT, resolution=32),
            machine * pin.SE3(np.eye(3), np.array([*centre, PILLAR_HEIGHT / 2])),
        )
        for centre, radius in bender.rollers(roller).values()
    ]
