"""Control nodes: how a parent chooses which children to tick.

The semantics are BehaviorTree.CPP v4's. py_trees' ``Sequence`` and ``Selector`` already behave
like BT.CPP's ``Sequence``/``Fallback`` with ``memory=True`` (resume at the running child, start
over after a result) and like ``ReactiveSequence``/``ReactiveFallback`` with ``memory=False``
(re-tick earlier children each tick and halt a running later child when an earlier one decides),
so those four are py_trees' classes under BT.CPP's names. ``SequenceWithMemory`` (resume at the
failed child) and ``Parallel`` (success/failure thresholds, finished children not re-ticked)
have no py_trees equivalent and are written here on py_trees' ``Composite``.
"""

from __future__ import annotations

from collections.abc import Iterator

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.node import Node
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register


class Control(Node):
    """Mixin of control nodes: one or more children."""

    KIND = "control"
    CHILDREN = (1, None)


@register
class Sequence(Control, py_trees.composites.Sequence):
    """Tick children in order while they succeed; a RUNNING child is resumed on the next tick,
    a failure fails the sequence and the next run starts over from the first child."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, memory=True, children=children)


@register
class ReactiveSequence(Control, py_trees.composites.Sequence):
    """Tick all children from the first every tick; when an earlier child fails or runs,
    a running later child is halted in the same tick."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, memory=False, children=children)


@register
class Fallback(Control, py_trees.composites.Selector):
    """Tick children in order until one succeeds; a RUNNING child is resumed on the next tick."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, memory=True, children=children)


@register
class ReactiveFallback(Control, py_trees.composites.Selector):
    """Tick children from the first every tick until one succeeds; when an earlier child succeeds
    or runs, a running later child is halted in the same tick."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, memory=False, children=children)


@register
class SequenceWithMemory(Control, py_trees.composites.Composite):
    """Like Sequence, but after a failure the next run resumes at the child that failed
    instead of starting over (children that succeeded are not ticked again)."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.resume_index = 0

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        for index in range(self.resume_index, len(self.children)):
            child = self.children[index]
            self.current_child = child
            yield from child.tick()
            if child.status == Status.RUNNING:
                self.resume_index = index
                self.status = Status.RUNNING
                yield self
                return
            if child.status == Status.FAILURE:
                self.resume_index = index
                self.stop(Status.FAILURE)
                yield self
                return
        self.resume_index = 0
        self.stop(Status.SUCCESS)
        yield self


@register
class Parallel(Control, py_trees.composites.Composite):
    """Tick every unfinished child each tick. SUCCESS once ``success_count`` children succeeded,
    FAILURE once ``failure_count`` failed or success became impossible; the running children
    are then halted. Negative counts count from the number of children (-1 = all)."""

    PORTS = (
        In("success_count", int, -1, "children that must succeed; -1 = all"),
        In("failure_count", int, 1, "failures that fail the node; -1 = all"),
    )

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.finished: set[int] = set()

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        problems = []
        for port in ("success_count", "failure_count"):
            value = ports[port].literal
            if ports[port].key is None and (value == 0 or abs(value) > n_children + (value < 0)):
                problems.append(f"{port} {value} is impossible with {n_children} children")
        return problems

    def _threshold(self, port: str) -> int:
        value = self.get(port)
        return max(len(self.children) + value + 1, 0) if value < 0 else value

    def initialise(self) -> None:
        self.finished.clear()

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        need_success = self._threshold("success_count")
        need_failure = self._threshold("failure_count")
        for index, child in enumerate(self.children):
            if index in self.finished:
                continue
            yield from child.tick()
            if child.status in (Status.SUCCESS, Status.FAILURE):
                self.finished.add(index)
            successes = sum(self.children[i].status == Status.SUCCESS for i in self.finished)
            failures = len(self.finished) - successes
            if successes >= need_success:
                self._finish(Status.SUCCESS)
                yield self
                return
            if failures >= need_failure or len(self.children) - failures < need_success:
                self._finish(Status.FAILURE)
                yield self
                return
        self.status = Status.RUNNING
        yield self

    def _finish(self, status: Status) -> None:
        for child in self.children:
            if child.status == Status.RUNNING:
                child.stop(Status.INVALID)
        self.stop(status)
