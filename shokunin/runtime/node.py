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
import math
from collections.abc import Callable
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
        """BT.CPP 4's pre- and post-conditions (``PRE_CONDITIONS``, ``POST_CONDITIONS``), wrapped
        round this node's own tick and stop: a pre-condition that holds as the node starts
        decides its status without ticking it (``_while``: skipped when it does not hold, and
        halted and skipped if it stops holding while the node runs); the post-condition scripts
        run as it finishes (before its parent sees the result) or, ``_onHalted``, when it is
        halted."""
        tick, stop = self.tick, self.stop
        checks = [(name, conditions[name], status) for name, status in PRE_CONDITIONS.items() if name in conditions]
        keep_while = conditions.get("_while")
        posts = {
            status: [(name, conditions[name]) for name in (POST_CONDITIONS[status], "_post") if name in conditions]
            for status in POST_CONDITIONS
        }
        has_posts = any(posts.values())

        def finished() -> None:  # a node that just returned SUCCESS or FAILURE
            for name, script in posts.get(self.status, ()):
                self._run(script, name, False)

        def conditioned_tick():
            self.skipped = False
            verdict = None
            if self.status != Status.RUNNING:
                for name, script, status in checks:
                    if self._run(script, name, True):
                        verdict = status
                        break
            if verdict is None and keep_while is not None and not self._run(keep_while, "_while", True):
                verdict = SKIPPED  # not started, or halted: _while is checked while the node runs too
            if verdict is SKIPPED:
                self.skip()
                yield self
            elif verdict is not None:
                self.status = verdict
                finished()
                yield self
            elif not has_posts:
                yield from tick()
            else:
                for node in tick():
                    if node is self:
                        finished()  # before the parent sees the result
                    yield node

        def conditioned_stop(new_status: Status) -> None:
            halted = new_status == Status.INVALID and self.status == Status.RUNNING
            stop(new_status)
            if halted:
                self._run(conditions["_onHalted"], "_onHalted", False)

        self.tick = conditioned_tick
        if "_onHalted" in conditions:
            self.stop = conditioned_stop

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
