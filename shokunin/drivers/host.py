"""Serving the simulated drivers on the bus: in the runner's process (embedded, the default of
``shokunin run``) or as a process of their own (``shokunin drivers --listen ENDPOINT``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from shokunin import lazy
from shokunin.bus import open_session
from shokunin.drivers.arm import SimArm
from shokunin.drivers.bender import Bender
from shokunin.drivers.camera import SimCamera
from shokunin.drivers.canbus import CanLink
from shokunin.drivers.ft import SimFT
from shokunin.drivers.gripper import SimGripper
from shokunin.drivers.stepper_drive import SimDrive
from shokunin.drivers.wire import TrueWire
from shokunin.drivers.workpiece import hand_over, place, settled
from shokunin.drivers.world import TrueWorld
from shokunin.faults import FaultKind, FaultPlan
from shokunin.runtime.clock import PHYSICS_DEVICE, STEP_S, WHOLE_CELL, SimClock
from shokunin.runtime.context import DEFAULT_SEED
from shokunin.runtime.errors import LoadError
from shokunin.scene import DEFAULT_SCENE, ENGINES, Scene, load_scene
from shokunin.security import BusSecurity
from shokunin.skills.geometry.scanner import SHINY_WIRE
from shokunin.skills.motion.robot import Robot

# The faults MuJoCo's physics has no place for, and why (refused on load)
NOT_ON_MUJOCO = {
    FaultKind.IN_HAND_SLIP: "slip is physical on MuJoCo: a pen pressed past its grip's friction turns in the fingers",
    FaultKind.PLATE_SLIP: "slip is physical on MuJoCo: the workpiece sits in the fingers where they closed on it",
    FaultKind.PEN_OFFSET: "on MuJoCo a pen sits in the fingers where they close on it",
    FaultKind.LOST_SURFACE: "MuJoCo's surface has no gaps",
}


def check_engine(scene: Scene, engine: str | None, faults: FaultPlan | None, where: str = "--engine") -> str:
    """The engine the drivers step (``engine``, else the scene's); LoadError for what it cannot
    simulate: a wire beside pens or a workpiece (the fingers take the wire as the native world
    does, the rest as MuJoCo's pads hold it: not both in one cell), or a fault it has no place
    for (NOT_ON_MUJOCO, a scene fault later than the start)."""
    engine = engine or scene.engine
    if engine not in ENGINES:
        raise LoadError.single(where, f"unknown engine {engine!r} (expected one of: {', '.join(ENGINES)})")
    if engine != "mujoco":
        return engine
    if scene.wire is not None and (scene.pens or scene.part is not None):
        raise LoadError.single(
            where, f"scene {scene.id!r}: on MuJoCo a cell with a wire has no pens nor workpiece (use native)"
        )
    for fault in faults.faults if faults is not None else []:
        if fault.kind in NOT_ON_MUJOCO:
            raise LoadError.single(fault.where, f"{fault.kind} is not a fault on MuJoCo: {NOT_ON_MUJOCO[fault.kind]}")
        if fault.driver == "scene" and fault.trigger != "start":
            raise LoadError.single(fault.where, f"{fault.kind}: on MuJoCo the scene's objects move only at the start")
    return engine


class DriverHost:
    """The simulated cell's drivers, listening on ``listen`` endpoints; the scene gives the arm
    model and the true world (its pens, or the workpiece in the hand: ``part`` replaces the
    scene's); the sensors' noise and the workpiece's grasp are drawn from ``seed``; ``security``:
    who may reach them (shokunin.security). A scene with a bending machine has its ``bender``
    driver talk to the drive at ``can`` (a real one, or one ``shokunin drive-sim`` serves), or to
    a simulated drive of its own on a virtual CAN bus; ``can_log``: a file every CAN frame is
    written to.

    They step on one simulated clock: ``clock`` (an embedded cell's, in lockstep with its run),
    or one of their own paced at ``rate`` × real time. ``engine`` (default: the scene's) is whose
    physics they read and drive: ``native`` (their own models), or ``mujoco`` (one
    :class:`~shokunin.engines.mujoco.physics.MujocoCell`, stepped first in every step of the
    clock, the true world following its bodies; a bend cell's wire stays the native model's,
    laid in MuJoCo where it lies)."""

    def __init__(
        self,
        listen: list[str],
        scene: str = DEFAULT_SCENE,
        rate: float = 1.0,
        clock: SimClock | None = None,
        faults: FaultPlan | None = None,
        arm: str | None = None,
        seed: int = DEFAULT_SEED,
        security: BusSecurity | None = None,
        part: str | None = None,
        can: CanLink | None = None,
        can_log: str | None = None,
        record: str | None = None,
        engine: str | None = None,
    ):
        lazy.load_all()  # before the drivers' threads start (shokunin.lazy)
        self.endpoints = list(listen)
        self.scene = load_scene(scene, arm, part)
        self.engine_name = check_engine(self.scene, engine, faults)
        self.world = TrueWorld(self.scene, faults)
        self.own_clock = clock is None
        self.clock = clock if clock is not None else SimClock(STEP_S, rate)
        self.recording = None
        if record is not None:  # the driver side of the bus, both ways, as MCAP: opened before any driver starts
            from shokunin.recording import Recording

            try:
                self.recording = Recording(record, self.clock.now)
            except OSError as exc:
                raise LoadError.single(f"--record {record}", f"cannot write the recording: {exc.strerror}") from None
            self.recording.metadata(
                "drivers", {"scene": scene, "robot": self.scene.arm.name, "seed": seed, "listen": listen, "rate": rate}
            )
        if faults is not None:
            faults.start(self.clock)  # bus faults' after_s counts from the drivers' start
        self.session = open_session(listen=listen, security=security)
        robot = Robot(self.scene.arm, opening=self.scene.gripper_opening)
        part = self.scene.part
        self.workpiece = None if part is None else (hand_over if part.held else place)(self.scene, robot, seed)
        if self.scene.wire is not None:  # a bend cell's wire, where the operator left it
            self.world.wire = TrueWire(self.scene.wire, np.random.default_rng((seed, 24)))
            self.world.place(self.scene.wire.name, self.scene.wire.pose)
        if self.workpiece is not None and part.held:
            self.world.hold(self.workpiece.name, self.workpiece.in_hand)
        elif self.workpiece is not None:
            self.world.place(self.workpiece.name, self.workpiece.pose)
        q0 = self.workpiece.q0 if self.workpiece is not None else robot.home
        self._closed = False  # on MuJoCo: the fingers told to close, when the true world last followed them
        self.engine = self._mujoco(robot, q0, faults) if self.engine_name == "mujoco" else None
        lockstep = self.clock.rate is None  # in lockstep, the run counts on every state arriving (at flush)
        common = {"faults": faults, "lockstep": lockstep}
        self.arm = SimArm(self.session, robot, q0, self.clock, engine=self.engine, **common)
        self.gripper = SimGripper(self.session, self.arm, self.world, self.clock, engine=self.engine, **common)
        self.ft = SimFT(self.session, self.arm, self.world, self.clock, seed=seed, engine=self.engine, **common)
        self.arm.ft = self.ft  # force mode closes its loop on the same contact model
        self.arm.world = self.world  # a compliant hold yields to the true world's pulls
        self.camera = (
            SimCamera(
                self.session,
                self.arm,
                self.world,
                self.scene.camera,
                self.clock,
                self.workpiece,
                seed=seed,
                engine=self.engine,  # MuJoCo renders what the camera sees; None: it ray casts the true world
                **common,
            )
            if self.scene.camera
            else None
        )
        if self.engine is not None and self.camera is not None and self.world.wire is not None:
            self.camera.geom_materials.update({int(g): SHINY_WIRE for g in self.engine.ids.wire_geoms})
        self.drive = self.bender = None
        if self.scene.machine is not None:  # the bending machine: its driver, and its drive unless one is on `can`
            if can is None:
                can = CanLink("virtual", f"shokunin-bender-{self.session.info.zid()}")
                where = np.radians(np.random.default_rng((seed, 23)).uniform(-30.0, 30.0))  # as the last run left it
                self.drive = SimDrive(can, angle=float(where), faults=faults, report=self._bender_fault)
                self.clock.every(STEP_S, self._machine_step, "bender")
            self.bender = Bender(self.session, self.clock, can, can_log=can_log, **common)
        elif can is not None:
            raise LoadError.single("--can-interface", f"scene {self.scene.id!r} has no machine (role machine)")
        self.drivers = [d for d in (self.arm, self.gripper, self.ft, self.camera, self.bender) if d is not None]
        if self.recording is not None:
            for driver in self.drivers:
                driver.endpoint.tap = self.recording.message
        if lockstep:
            self.clock.settle(self.flush)
        self.failures: list[tuple[str, str]] = []  # drivers whose step raised, and what (SimClock.on_failure)
        self.clock.on_failure(self._driver_failed)

    def _mujoco(self, robot: Robot, q0: np.ndarray, faults: FaultPlan | None):
        """The cell in MuJoCo, its objects where they truly are, the arm at ``q0``, a workpiece
        handed over in the fingers, a parked block for each `blocked` fault of ``faults``; stepped
        on the clock before any driver (they step in the order they were added), so that each
        driver's step reads the physics of that instant."""
        from shokunin.engines.mujoco.physics import MujocoCell

        blocks = [f.params["height"] for f in faults.faults if f.kind == FaultKind.BLOCKED] if faults else []
        engine = MujocoCell(replace(self.scene, objects=list(self.world.objects.values())), robot, blocks)
        engine.reset(q0)
        if self.workpiece is not None and self.workpiece.in_hand is not None:
            engine.hand_over(self.workpiece.name, self.workpiece.in_hand)
            with engine.lock:  # the grip squared it between the pads: its truth is where it settled
                self.workpiece = settled(self.workpiece, engine.in_hand(self.workpiece.name))
        elif self.workpiece is not None:
            engine.set_body_pose(self.workpiece.name, self.workpiece.pose)
        self._lay(engine)
        self._follow(engine)
        self.clock.every(STEP_S, lambda dt: self._engine_step(engine), PHYSICS_DEVICE)
        return engine

    def _engine_step(self, engine) -> None:
        """One step of the MuJoCo cell, a bend cell's wire and roller laid where the true world
        has them; the true world follows it."""
        self._lay(engine)
        with engine.lock:
            engine.step()
        self._follow(engine)

    def _lay(self, engine) -> None:
        """A bend cell in MuJoCo as the true world has it now: the bending roller where the drive
        turned it; the wire's shape where it lies, or in the hand, and its pull on the hand."""
        world = self.world
        if self.scene.machine is None and world.wire is None:
            return
        with world.lock:
            roller, wire, held, drag = world.roller, world.wire, world.held, world.drag
            name = wire.stock.name if wire is not None else None
            pose = (world.in_hand if held == name else world.poses[name]) if wire is not None else None
        with engine.lock:
            if self.scene.machine is not None:
                engine.turn_roller(roller)
            if wire is not None:
                engine.lay_wire(wire.shape, pose, held == name)
                engine.pull(drag)

    def _follow(self, engine) -> None:
        """The true world as MuJoCo has it: where the pens and the workpiece are, what the
        fingers hold and how (the camera and the gripper's truth read it). A bend cell's wire
        stays the true world's: taken when the fingers are told to close on it and let go when
        told to open, as natively (MuJoCo's pads then stop on its segments)."""
        with engine.lock:
            held = engine.held()
            poses = {name: engine.body_pose(name) for name in engine.ids.bodies}
            in_hand = engine.in_hand(held) if held in engine.ids.bodies else None
            closed = engine.closed
        if self.world.wire is None:
            self.world.follow(poses, held, in_hand)
        elif closed != self._closed:
            self._closed = closed
            tcp, gripper = self.arm.robot.fk(self.arm.configuration()), self.arm.robot.gripper
            if closed:
                self.world.grasp(tcp, gripper.max_opening, gripper.pad_depth)
            else:
                self.world.release(tcp)

    def _driver_failed(self, device: str, error: str) -> None:
        """A driver whose step raised is lost: its liveliness goes, so every client sees it gone;
        the clock's own failure, or MuJoCo's, takes every driver (nothing they read moves any more)."""
        self.failures.append((device, error))
        for driver in self.drivers:
            if device == driver.endpoint.device or device in WHOLE_CELL:
                driver.endpoint.withdraw()

    def _machine_step(self, dt: float) -> None:
        """A step of the drive, whose roller bends the true wire, which loads the roller."""
        self.drive.step(dt)
        self.world.turn_roller(self.drive.angle, self.arm.robot.fk(self.arm.configuration()))
        self.drive.load = self.world.roller_load()

    def _bender_fault(self, fault) -> None:
        """A fault the drive fired, on the bus for the run's journal; a ``wire_unseated`` turns
        the held wire in the fingers, about the axis through the pads, as the roller comes on."""
        if fault.kind == FaultKind.WIRE_UNSEATED:
            self.world.turn_in_hand(np.radians(fault.params["angle_deg"]))
        self.bender.endpoint.publish("fault", {"driver": "bender", **fault.event()})

    def flush(self) -> None:
        """Send the drivers' latest states, held back in lockstep until the run is about to wake."""
        for driver in self.drivers:
            driver.endpoint.flush()

    def sent(self) -> dict[tuple[str, str], int]:
        """How many messages each driver published, by (device, topic)."""
        return {(d.endpoint.device, topic): n for d in self.drivers for topic, n in dict(d.endpoint.sent).items()}

    def close(self) -> None:
        if self.own_clock:
            self.clock.close()  # nothing steps while the drivers close
        for driver in reversed(self.drivers):
            driver.close()
        if self.drive is not None:
            self.drive.close()
        if self.engine is not None:
            self.engine.close()
        self.session.close()
        if self.recording is not None:
            self.recording.close()
