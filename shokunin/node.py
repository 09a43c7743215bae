"""The base of every shokunin behaviour, on top of py_trees.

Every node is a py_trees behaviour and keeps py_trees' lifecycle: ``initialise`` when it starts,
``update`` on each tick, ``terminate`` when it stops (``INVALID`` meaning it was halted). This
module adds what BehaviorTree.CPP users expect and py_trees leaves out:

- ports declared on the class (``PORTS``) and bound when the tree loads; ``get`` and ``set``
  read and write them, whether they hold a literal or a blackboard entry;
- a path from the root, naming the node in errors and in the journal;
- status changes reported as they happen, so the journal has one event per change, in order,
  including the halts that py_trees performs without ticking the node.
"""

from __future__ import annotations

import abc
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

import py_trees
from py_trees.common import Status

from .blackboard import Binding, Blackboard
from .errors import PortError
from .ports import Port, accepts, type_name

_NO_DEFAULT: Any = object()
StatusListener = Callable[["Node", Status], None]


class RunContext:
    """What the nodes of one running tree share: blackboard, clock, event sink, wake-up signal."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, connect: tuple[str, ...] = (), faults: Any = None,
                 scene: str = "cylinder", rate: float = 1.0, arm: str | None = None):  # fmt: skip
        self.connect = connect  # bus endpoints of drivers running elsewhere; none: embedded drivers
        self.faults = faults  # the FaultPlan the embedded drivers inject
        self.scene_name = scene  # the cell: the tree's `scene` parameter; the embedded drivers simulate it
        self.arm = arm  # the tree's `robot` parameter: another arm on the cell's base (None: the scene's)
        self._scene = None
        self.rate = rate  # the embedded simulation's speed, × real time
        self._bus = None
        self._host = None
        self.lost_drivers: list[str] = []  # drivers whose liveliness disappeared during the run
        self._robots: dict[str, Any] = {}
        self.blackboard = Blackboard()
        self.clock = clock
        self.started = clock()
        self.wakeup = threading.Event()  # set by async work that finished, so the runner ticks at once
        self.status_listeners: list[StatusListener] = []
        self.event_listeners: list[Callable[..., None]] = []
        self.figures: dict[str, Any] = {}  # the workflow's results, written into the result event
        self.wake_times: list[float] = []  # clock times at which a node needs a tick (deadlines)

    @property
    def bus(self):
        """The bus client of this run: connected to ``connect`` endpoints, or, with none, to
        simulated drivers started in this process on first use (embedded mode)."""
        if self._bus is None:
            from .bus import BusClient, free_endpoint, open_session

            endpoints = list(self.connect)
            if not endpoints:
                from .drivers.host import DriverHost

                endpoints = [free_endpoint()]
                self._host = DriverHost(endpoints, scene=self.scene_name, rate=self.rate, faults=self.faults, arm=self.arm)
            self._bus = BusClient(open_session(connect=endpoints))
            self._bus.on_lost(self.lost_drivers.append)
            self._bus.on_fault(lambda device, message: self.emit("fault", **{"driver": device, **message}))
        return self._bus

    @property
    def scene(self):
        """The cell this run works in (objects, pens, camera), loaded once."""
        if self._scene is None:
            from .scene import load_scene

            self._scene = load_scene(self.scene_name, self.arm)
        return self._scene

    def robot(self, arm: str):
        """The kinematic model of ``arm``, loaded once per run."""
        if arm not in self._robots:
            from .skills.robot import Robot

            self._robots[arm] = Robot(arm)
        return self._robots[arm]

    @property
    def uses_bus(self) -> bool:
        return self._bus is not None

    def close(self) -> None:
        """Close the bus client and any embedded drivers."""
        bus, host, self._bus, self._host = self._bus, self._host, None, None
        try:
            if bus is not None:
                bus.close()
                bus.session.close()
        finally:
            if host is not None:
                host.close()

    def wake_at(self, when: float) -> None:
        """Ask the runner for a tick at clock time ``when`` (a deadline), even between tick periods."""
        self.wake_times.append(when)

    def emit(self, event: str, /, **fields: Any) -> None:
        """Send a journal event (fault, recovery, log, error) to whoever listens."""
        for listener in self.event_listeners:
            listener(event, **fields)

    def _status_changed(self, node: Node, status: Status) -> None:
        for listener in self.status_listeners:
            listener(node, status)


class Node:
    """Mixin for all shokunin behaviours; combine with a py_trees class (``Node`` first)."""

    KIND: ClassVar[str] = ""
    PORTS: ClassVar[tuple[Port, ...]] = ()
    PORT_MAP: ClassVar[dict[str, Port]] = {}
    CHILDREN: ClassVar[tuple[int, int | None]] = (0, 0)  # fewest and most children (None: no limit)

    path: str = ""
    context: RunContext
    _bindings: dict[str, Binding] = {}
    _blackboard: Blackboard
    _observer: Callable[[Node, Status], None] | None = None
    _status: Status = Status.INVALID

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.PORT_MAP = {port.name: port for port in cls.PORTS}
        reserved = set(cls.PORT_MAP) & {"name", "children", "child"}
        if reserved or len(cls.PORT_MAP) != len(cls.PORTS):
            raise TypeError(f"{cls.__name__}: port names must be unique and not {sorted(reserved) or 'repeated'}")

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        """Load-time checks beyond port types (thresholds against children, ranges); messages."""
        return []

    @staticmethod
    def check_choice(ports: dict[str, Binding], port: str, choices) -> list[str]:
        """For :meth:`check_ports`: a port given as a literal must be one of ``choices``."""
        binding = ports.get(port)
        if binding is not None and binding.key is None and binding.literal not in choices:
            return [f"{port} {binding.literal!r} is not one of {', '.join(choices)}"]
        return []

    def bind(self, path: str, bindings: dict[str, Binding], context: RunContext) -> None:
        """Attach the node to its tree: its path, port values and shared context."""
        self.path = path
        self._bindings = bindings
        self.context = context
        self._blackboard = context.blackboard
        self._observer = context._status_changed

    @property
    def status(self) -> Status:
        return self._status

    @status.setter
    def status(self, value: Status) -> None:
        if value is not self._status:
            self._status = value
            if self._observer is not None:
                self._observer(self, value)

    def get(self, port: str, default: Any = _NO_DEFAULT) -> Any:
        """Read an input port: its literal, or its blackboard entry checked against the port type.

        ``default`` is returned when the entry is not set; without it a missing entry is a PortError.
        """
        binding = self._bindings[port]
        if binding.key is None:
            return binding.literal
        try:
            value = self._blackboard.read(binding.key, binding.fields)
        except PortError as exc:
            if default is not _NO_DEFAULT:
                return default
            raise PortError(f"{self.path}: port '{port}': {exc}") from None
        expected = self.PORT_MAP[port].type
        if not accepts(value, expected):
            raise PortError(
                f"{self.path}: port '{port}' expects {type_name(expected)}, "
                f"entry '{binding.key}' holds {type(value).__name__} {value!r}"
            )
        return value

    def set(self, port: str, value: Any) -> None:
        """Write an output port to its blackboard entry (a no-op when the port is not connected)."""
        binding = self._bindings[port]
        if binding.key is None:
            return
        expected = self.PORT_MAP[port].type
        if not accepts(value, expected):
            raise PortError(f"{self.path}: port '{port}' expects {type_name(expected)}, got {type(value).__name__}")
        self._blackboard.write(binding.key, value)


class Action(Node, py_trees.behaviour.Behaviour):
    """A leaf that acts: subclasses implement ``update`` (and ``initialise``/``terminate``)."""

    KIND = "action"

    def __init__(self, name: str):
        super().__init__(name=name)


class Condition(Node, py_trees.behaviour.Behaviour):
    """A leaf that only tests: it never returns RUNNING, never blocks, never moves hardware."""

    KIND = "condition"

    def __init__(self, name: str):
        super().__init__(name=name)

    @abc.abstractmethod
    def check(self) -> bool:
        """True for SUCCESS, False for FAILURE."""

    def update(self) -> Status:
        return Status.SUCCESS if self.check() else Status.FAILURE
