"""The robot cell as a tree's resources: the bus client, the scene and the robot models that the
workflow nodes use (:class:`shokunin.runtime.context.Resources`).

The tree chooses its cell: its ``scene`` parameter names the scene file (the arm, the objects,
the camera), ``robot`` may put another arm on the scene's base and ``plate`` another workpiece in
a scan cell's hand. With no ``connect`` endpoints
the cell's simulated drivers are started in this process on first use (embedded mode), so a tree
that never touches a device starts none; ``engine`` is whose physics they step (the scene's by
default: native, or mujoco).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from shokunin.runtime.clock import STEP_S, WHOLE_CELL, Clock, SimClock
from shokunin.runtime.context import DEFAULT_SEED, EventSink
from shokunin.runtime.errors import ShokuninError
from shokunin.runtime.loader import TreeSpec
from shokunin.scene import DEFAULT_SCENE, check_arm, check_part

DELIVERY_S = 10.0  # wall seconds the lockstep waits for the bus to deliver what the drivers sent


class Cell:
    """A tree's robot cell: devices on the bus (embedded simulation, or ``connect`` endpoints
    where drivers are served), the scene it works in, and robot models loaded once a run."""

    def __init__(
        self,
        scene: str = DEFAULT_SCENE,
        arm: str | None = None,
        connect: tuple[str, ...] = (),
        faults: Any = None,
        rate: float | None = None,
        security: Any = None,
        part: str | None = None,
        can_log: str | None = None,
        engine: str | None = None,
    ):
        if arm is not None:
            check_arm(arm, "tree parameter 'robot'")
        if part:
            part = check_part(part, "tree parameter 'plate'", Path.cwd())
        self.part = part or None  # another workpiece in the hand than the scene's (None: the scene's)
        self.scene_name = scene
        self.arm = arm  # another arm on the scene's base (None: the scene's)
        self.connect = tuple(connect)  # bus endpoints of drivers running elsewhere; none: embedded drivers
        self.faults = faults  # the FaultPlan the embedded drivers inject
        self.rate = rate  # the embedded simulation's speed, × real time; None: as fast as it computes
        # the run's clock: the embedded simulation's, or wall time for drivers served apart
        self.clock = Clock() if connect else SimClock(STEP_S, rate)
        if not connect:
            self.clock.on_failure(self._driver_failed)
        self.security = security  # the BusSecurity of the connection to ``connect`` (shokunin.security)
        self.can_log = can_log  # a file the embedded bending machine's CAN frames are written to
        self.seed = DEFAULT_SEED
        self.lost_drivers: list[str] = []  # drivers whose liveliness disappeared during the run
        self._losses = threading.Condition()  # told of each one lost, and of the bus closing (Cell.lost)
        self.lost_reasons: dict[str, str] = {}  # an embedded driver whose step raised: what it raised
        self._emit: EventSink = lambda event, **fields: None
        self._bus = None
        self._taps: list = []  # told every bus message (Cell.tap)
        self._host = None
        self._scene = None
        self._robots: dict[str, Any] = {}
        self.engine = engine  # the embedded drivers' physics (None: the scene's)
        if not connect and (engine or faults is not None):  # what the engine cannot simulate is a load error
            from shokunin.drivers.host import check_engine

            check_engine(self.scene, engine, faults)

    @classmethod
    def for_tree(cls, tree: TreeSpec, **options: Any) -> Cell:
        """The cell a tree names with its ``scene`` and ``robot`` parameters."""
        return cls(
            scene=tree.params.get("scene") or DEFAULT_SCENE,
            arm=tree.params.get("robot") or None,
            part=tree.params.get("plate") or None,
            **options,
        )

    # -- Resources ------------------------------------------------------------------------------

    def open(self, emit: EventSink, seed: int) -> None:
        from shokunin.skills.motion.planning import seed_planners

        self._emit, self.seed = emit, seed
        seed_planners(seed)

    def _driver_failed(self, device: str, error: str) -> None:
        """An embedded driver's step raised (or the simulation's clock): the device is lost now,
        and the run says what it raised."""
        self.lost_reasons[device] = error
        self._lose(device)

    def _lose(self, device: str) -> None:
        """``device`` is lost (its liveliness went, or its step raised): whoever waits in
        :meth:`lost` is told. Once the simulation's clock failed, the drivers that the host
        withdraws for it are not lost of their own: the run names the clock alone, whenever
        their liveliness reaches the bus; so too once MuJoCo's physics failed."""
        with self._losses:
            if any(whole in self.lost_reasons for whole in WHOLE_CELL) and device not in self.lost_reasons:
                return
            self.lost_drivers.append(device)
            self._losses.notify_all()

    def lost(self, wait_s: float) -> list[str]:
        """The drivers lost so far; with none yet, waiting up to ``wait_s`` seconds for one while
        the bus is open."""
        with self._losses:
            self._losses.wait_for(lambda: self.lost_drivers or self._bus is None, wait_s)
            return list(self.lost_drivers)

    def close(self) -> None:
        """Close the bus client and any embedded drivers."""
        with self._losses:
            bus, host, self._bus, self._host = self._bus, self._host, None, None
            self._losses.notify_all()  # nothing to wait for any more
        try:
            if bus is not None:
                bus.close()
                bus.session.close()
        finally:
            self.clock.close()  # nothing steps while the drivers close
            if host is not None:
                host.close()

    # -- what the nodes use ---------------------------------------------------------------------

    @property
    def bus(self):
        """The bus client of this run: connected to ``connect`` endpoints, or, with none, to
        simulated drivers started in this process on first use (embedded mode)."""
        if self._bus is None:
            from shokunin.bus import BusClient, free_endpoint, open_session

            endpoints = list(self.connect)
            if not endpoints:
                from shokunin.drivers.host import DriverHost

                endpoints = [free_endpoint()]
                self._host = DriverHost(
                    endpoints,
                    scene=self.scene_name,
                    clock=self.clock,
                    faults=self.faults,
                    arm=self.arm,
                    seed=self.seed,
                    part=self.part,
                    can_log=self.can_log,
                    engine=self.engine,
                )
            self._bus = BusClient(
                open_session(connect=endpoints, security=self.security if self.connect else None), clock=self.clock
            )
            if self._host is not None and self.rate is None:
                self._lockstep(self._host, self._bus)
            self._bus.on_lost(self._lose)
            self._bus.on_fault(self._journal_fault)
            for callback in self._taps:
                self._bus.tap(callback)
        return self._bus

    def tap(self, callback) -> None:
        """Have ``callback(key, message)`` told every message on the bus (``BusClient.tap``)
        from when the bus opens: a recording, a live view."""
        self._taps.append(callback)
        if self._bus is not None:
            self._bus.tap(callback)

    def record(self, recording) -> None:
        """Have ``recording`` (shokunin.recording) told every message on the bus, and shown in
        3D as this cell's."""
        from shokunin.recording import CellViews

        recording.views.append(CellViews(self.robot(self.scene.arm), self.scene))
        self.tap(recording.message)

    def _journal_fault(self, device: str, message: dict[str, Any]) -> None:
        """Journal a fault a driver fired: embedded drivers keep the run's clock, so it is
        journaled at the instant it fired, not when its message arrived (which varies)."""
        at_s = message.get("at_s")
        embedded = self._host is not None and self.faults is not None and isinstance(at_s, int | float)
        at = self.faults.started + at_s if embedded else None
        self._emit("fault", at=at, **{"driver": device, **message})

    def _lockstep(self, host, bus) -> None:
        """In lockstep the run sees, at every instant it wakes at, all that the drivers published
        until then: the clock waits for the bus to deliver it (shokunin.runtime.clock)."""
        end = time.monotonic() + DELIVERY_S
        for driver in host.drivers:  # until the drivers' sessions learn of this client's subscribers
            if not driver.endpoint.wait_heard(max(end - time.monotonic(), 0.0)):
                break

        def delivered() -> None:  # after the host's flush
            sent, gone = host.sent(), [d.endpoint.device for d in host.drivers if d.endpoint.withdrawn]
            bus.wait_delivered(sent, gone, DELIVERY_S)  # False: lost on the way, the run goes on out of lockstep for it

        self.clock.settle(delivered)

    @property
    def scene(self):
        """The cell this run works in (objects, pens, camera), loaded once."""
        if self._scene is None:
            from shokunin.scene import load_scene

            self._scene = load_scene(self.scene_name, self.arm, self.part)
        return self._scene

    @property
    def engine_name(self) -> str | None:
        """Whose physics the embedded drivers step (``native`` or ``mujoco``); None: drivers
        served apart, whose physics the run cannot know."""
        return None if self.connect else self.engine or self.scene.engine

    def simulated_workpiece(self):
        """The embedded simulation's workpiece in the hand, with its ground truth
        (:class:`~shokunin.drivers.workpiece.Workpiece`), for a result's figures; None when the
        drivers are served apart (or real): a tree never decides on it."""
        _ = self.bus  # the embedded drivers start with the bus
        return self._host.workpiece if self._host is not None else None

    def simulated_world(self):
        """The embedded simulation's true world (:class:`~shokunin.drivers.world.TrueWorld`: a
        bend cell's true wire), for a result's figures; None when the drivers are served apart
        (or real): a tree never decides on it."""
        _ = self.bus  # the embedded drivers start with the bus
        return self._host.world if self._host is not None else None

    def robot(self, arm: str):
        """The kinematic model of ``arm``, loaded once per run."""
        if arm not in self._robots:
            from shokunin.skills.motion.robot import Robot

            self._robots[arm] = Robot(arm)
        return self._robots[arm]


def check_cell(tree: TreeSpec) -> None:
    """Load what a tree's ``scene`` parameter names, so that a scene or mesh file missing or wrong
    is a load error, found before anything runs; then each node's ``check_scene(ports, scene)``
    (a classmethod, as ``check_ports``; messages) for what only the cell tells: a mapping method
    that the surface's mesh cannot take. LoadError lists every problem. A tree with no ``scene``
    parameter names no cell, and a shipped scene with the parts it ships is known good (the tests
    load every one): nothing to check, and nothing heavy imported to validate it."""
    from shokunin.runtime.errors import LoadError, Problem
    from shokunin.scene import SCENES, load_scene

    name = tree.params.get("scene") or DEFAULT_SCENE
    shipped = not Path(name).is_file() and (SCENES / f"{name}.yaml").is_file()
    if "scene" not in tree.params or (shipped and not tree.params.get("plate")):
        return
    scene = load_scene(name, tree.params.get("robot") or None, tree.params.get("plate") or None)
    problems = [
        Problem(spec.loc, spec.path, message)
        for spec in tree.root.walk()
        if hasattr(spec.cls, "check_scene")
        for message in spec.cls.check_scene(spec.ports, scene)
    ]
    if problems:
        raise LoadError(problems)


def cell_of(node) -> Cell:
    """The robot cell of the tree ``node`` runs in; a clear error when the tree was run without one."""
    resources = node.context.resources
    if not isinstance(resources, Cell):
        raise ShokuninError(
            f"{node.path or type(node).__name__}: this node needs the robot cell, but the tree runs with "
            f"{type(resources).__name__} (give run_tree resources=Cell.for_tree(tree))"
        )
    return resources
