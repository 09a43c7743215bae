"""The base of every shokunin behaviour, on top of py_trees.

Every node is a py_trees behaviour and keeps py_trees' lifecycle: ``initialise`` when it starts,
``update`` on each tick, ``terminate`` when it stops (``INVALID`` meaning it was halted). This
module adds what BehaviorTree.CPP users expect and py_trees leaves out:

- ports declared on the class (``PORTS``) and bound when the tree loads; ``get`` and ``set``
  read and write them, whether they hold a literal or a blackboard entry;
- a path from the root, naming the node in errors and in the journal;
- status changes reported as they happen, so the journal has one event per change, in order,
  including the halts that py_trees performs without ticking the node;
- BT.CPP 4's pre- and post-conditions (``_skipIf``, ``_while``, ``_onSuccess`` …), a
  :class:`Conditioned` wrapper round the node's tick and stop, and its SKIPPED status.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Iterator
from typing import Any, ClassVar

import py_trees
from py_trees.common import Status

from shokunin.runtime.blackboard import Binding, Blackboard
from shokunin.runtime.context import RunContext
from shokunin.runtime.errors import PortError
from shokunin.runtime.ports import Port, accepts, type_name
from shokunin.runtime.script import Script, ScriptError

_NO_DEFAULT: Any = object()


class _Skipped:
    """BT.CPP 4's SKIPPED, which py_trees' Status lacks: what the journal says of a node that a
    pre-condition (or its children, or its rule) skipped. The node itself stays INVALID, as if
    never started, and sets ``skipped`` for its parent to pass over it."""

    name = "SKIPPED"

    def __repr__(self) -> str:
        return "SKIPPED"


SKIPPED: Any = _Skipped()
# BT.CPP 4's conditions any node takes, checked in this order as it starts: the status it then returns
PRE_CONDITIONS = {"_failureIf": Status.FAILURE, "_successIf": Status.SUCCESS, "_skipIf": SKIPPED}
POST_CONDITIONS = {Status.SUCCESS: "_onSuccess", Status.FAILURE: "_onFailure"}  # and "_post", "_onHalted"
CONDITIONS = (*PRE_CONDITIONS, "_while", *POST_CONDITIONS.values(), "_post", "_onHalted")


class Node:
    """Mixin for all shokunin behaviours; combine with a py_trees class (``Node`` first)."""

    KIND: ClassVar[str] = ""
    PORTS: ClassVar[tuple[Port, ...]] = ()
    PORT_MAP: ClassVar[dict[str, Port]] = {}
    CHILDREN: ClassVar[tuple[int, int | None]] = (0, 0)  # fewest and most children (None: no limit)
    FAILS_ON_ITS_OWN: ClassVar[bool] = False  # a decorator whose failure is its own, not its child's passed on

    path: str = ""
    context: RunContext
    _bindings: dict[str, Binding] = {}
    _blackboard: Blackboard
    _observer: Callable[[Node, Status], None] | None = None
    _status: Status = Status.INVALID
    skipped: bool = False  # this tick ended SKIPPED (see SKIPPED)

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

    @staticmethod
    def check_range(
        ports: dict[str, Binding], port: str, low: float, high: float = math.inf, above: bool = False
    ) -> list[str]:
        """For :meth:`check_ports`: a port given as a literal must be a finite number in
        [``low``, ``high``] (above ``low``, with ``above``)."""
        binding = ports.get(port)
        if binding is None or binding.key is not None:
            return []
        value = binding.literal
        number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not number or value > high or value < low or (above and value == low):
            bound = f"({low}, {high}]" if above else f"[{low}, {high}]"
            return [f"{port} must be a finite number in {bound}, got {value!r}"]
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

    def run_script(self, port: str, test: bool = False) -> Any:
        """Run the script a port holds on the blackboard: its value, or with ``test`` whether it
        holds; an error names the node and the script."""
        return self._run(self._bindings[port].literal, port, test)

    def _run(self, script: Script, label: str, test: bool) -> Any:
        try:
            return script.holds(self._blackboard.entries) if test else script.run(self._blackboard.entries)
        except ScriptError as exc:
            raise ScriptError(f"{self.path}: {label} {script.text!r}: {exc}") from None

    def add_conditions(self, conditions: dict[str, Script]) -> None:
        """Put this node under BT.CPP 4's pre- and post-conditions (:class:`Conditioned`): its
        ``tick``, and with ``_onHalted`` its ``stop``, become the wrapper's, which run its own."""
        conditioned = Conditioned(self, conditions)
        self.tick = conditioned.tick
        if conditioned.on_halted is not None:
            self.stop = conditioned.stop

    def skip(self) -> None:
        """End this tick SKIPPED: halted first if it was running, then INVALID (BT.CPP keeps a
        skipped node IDLE); the journal gets a SKIPPED event and the parent passes over it."""
        if self.status == Status.RUNNING:
            self.stop(Status.INVALID)
        elif self.status != Status.INVALID:
            self.status = Status.INVALID
        self.skipped = True
        if self._observer is not None:
            self._observer(self, SKIPPED)

    def end_as(self, child: Node) -> None:
        """Finish as ``child`` finished: SKIPPED, or its status."""
        if child.skipped:
            self.skip()
        else:
            self.stop(child.status)

    def set(self, port: str, value: Any) -> None:
        """Write an output port to its blackboard entry (a no-op when the port is not connected)."""
        binding = self._bindings[port]
        if binding.key is None:
            return
        expected = self.PORT_MAP[port].type
        if not accepts(value, expected):
            raise PortError(f"{self.path}: port '{port}' expects {type_name(expected)}, got {type(value).__name__}")
        self._blackboard.write(binding.key, value)


class Conditioned:
    """A node under BT.CPP 4's pre- and post-conditions, run as BT.CPP runs them round a tick.

    As the node starts, the first pre-condition that holds (``PRE_CONDITIONS``, in order) decides
    its status without ticking it; ``_while`` skips it when it does not hold, and halts and skips
    it if it stops holding while the node runs. Otherwise the node ticks, and as it finishes
    (before its parent sees the result) the post-condition scripts run (``POST_CONDITIONS``, then
    ``_post``). Halted while running, the node stops, then ``_onHalted`` runs.

    The wrapper's :meth:`tick` and :meth:`stop` stand in for the node's (:meth:`Node.add_conditions`),
    so every parent that ticks or halts the node goes through them."""

    def __init__(self, node: Node, conditions: dict[str, Script]):
        self.node = node
        self.node_tick, self.node_stop = node.tick, node.stop
        self.pre = [(name, conditions[name], status) for name, status in PRE_CONDITIONS.items() if name in conditions]
        self.keep_while = conditions.get("_while")
        self.post = {
            status: [(name, conditions[name]) for name in (POST_CONDITIONS[status], "_post") if name in conditions]
            for status in POST_CONDITIONS
        }
        self.has_post = any(self.post.values())
        self.on_halted = conditions.get("_onHalted")

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        node = self.node
        node.skipped = False
        verdict = None  # the status the pre-conditions decide, SKIPPED included; None: the node ticks
        if node.status != Status.RUNNING:
            for name, script, status in self.pre:
                if node._run(script, name, True):
                    verdict = status
                    break
        if verdict is None and self.keep_while is not None and not node._run(self.keep_while, "_while", True):
            verdict = SKIPPED  # not started, or halted: _while is checked while the node runs too
        if verdict is SKIPPED:
            node.skip()
            yield node
        elif verdict is not None:
            node.status = verdict
            self.finished()
            yield node
        elif not self.has_post:
            yield from self.node_tick()
        else:
            for behaviour in self.node_tick():
                if behaviour is node:
                    self.finished()  # before the parent sees the result
                yield behaviour

    def finished(self) -> None:
        """The post-conditions of the status the node just finished with."""
        for name, script in self.post.get(self.node.status, ()):
            self.node._run(script, name, False)

    def stop(self, new_status: Status) -> None:
        halted = new_status == Status.INVALID and self.node.status == Status.RUNNING
        self.node_stop(new_status)
        if halted:
            self.node._run(self.on_halted, "_onHalted", False)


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
