"""Control nodes: how a parent chooses which children to tick.

The semantics are BehaviorTree.CPP v4's, SKIPPED included (a skipped child is passed over; a
node whose children were all skipped is skipped). py_trees' ``Sequence`` and ``Selector`` behave
like BT.CPP's ``Sequence``/``Fallback`` with ``memory=True`` (resume at the running child, start
over after a result) and like ``ReactiveSequence``/``ReactiveFallback`` with ``memory=False``
(re-tick earlier children each tick and halt a running later child when an earlier one decides);
they are ported here, in their order of resets and halts, with SKIPPED added, which py_trees does
not have. ``SequenceWithMemory`` (resume at the failed child), ``Parallel`` (success/failure
thresholds, finished children not re-ticked), ``ParallelAll``, ``IfThenElse``, ``WhileDoElse``
and ``Switch2`` … ``Switch6`` have no py_trees equivalent and are written on its ``Composite``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import ClassVar

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.node import Node
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register
from shokunin.runtime.script import ENUMS, EQUAL_TOLERANCE


class Control(Node):
    """Mixin of control nodes: one or more children."""

    KIND = "control"
    CHILDREN = (1, None)


class _InOrder(Control, py_trees.composites.Composite):
    """Children ticked in order: from the one running (``MEMORY``) or from the first each tick."""

    MEMORY: ClassVar[bool] = True

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.index = 0  # the child to tick first
        self.ran = False  # a child of this run was not skipped


class _Sequence(_InOrder):
    """Children in order while they succeed, a SKIPPED one passed over; SKIPPED when all were.
    py_trees' ``Sequence`` ported (its resets and halts, in its order), SKIPPED added."""

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            for child in self.children:
                if child.status != Status.INVALID:
                    child.stop(Status.INVALID)
            self.initialise()
            self.index, self.ran = 0, False
        elif not self.MEMORY:
            self.index, self.ran = 0, False
        for index in range(self.index, len(self.children)):
            child = self.children[index]
            self.current_child = child
            yield from child.tick()
            if child.skipped:
                continue
            self.ran = True
            if child.status != Status.SUCCESS:
                self.index = index
                if not self.MEMORY:  # halt a later child left running
                    for later in self.children[index + 1 :]:
                        if later.status != Status.INVALID:
                            later.stop(Status.INVALID)
                if child.status == Status.RUNNING:
                    self.status = Status.RUNNING
                else:
                    self.stop(child.status)
                yield self
                return
        if self.ran:
            self.stop(Status.SUCCESS)
        else:
            self.skip()
        yield self


@register
class Sequence(_Sequence):
    """Tick children in order while they succeed; a RUNNING child is resumed on the next tick,
    a failure fails the sequence and the next run starts over from the first child."""


@register
class ReactiveSequence(_Sequence):
    """Tick all children from the first every tick; when an earlier child fails or runs,
    a running later child is halted in the same tick."""

    MEMORY = False


class _Fallback(_InOrder):
    """Children in order until one succeeds, a SKIPPED one passed over; SKIPPED when all were.
    py_trees' ``Selector`` ported (its resets and halts, in its order), SKIPPED added."""

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.current_child = self.children[0]
            self.initialise()
            self.index, self.ran = 0, False
        if self.MEMORY:
            for earlier in self.children[: self.index]:
                if earlier.status != Status.INVALID:
                    earlier.stop(Status.INVALID)
        else:
            self.index, self.ran = 0, False
        previous = self.current_child
        for index in range(self.index, len(self.children)):
            child = self.children[index]
            yield from child.tick()
            if child.skipped:
                continue
            self.ran = True
            if child.status in (Status.RUNNING, Status.SUCCESS):
                self.current_child, self.index = child, index
                if previous is not child:  # it interrupted: halt the children after it
                    for later in self.children[index + 1 :]:
                        if later.status != Status.INVALID:
                            later.stop(Status.INVALID)
                if child.status == Status.SUCCESS:
                    self.stop(Status.SUCCESS)
                else:
                    self.status = Status.RUNNING
                yield self
                return
        if self.ran:
            self.stop(Status.FAILURE)
            self.current_child = self.children[-1]
        else:
            self.skip()
        yield self


@register
class Fallback(_Fallback):
    """Tick children in order until one succeeds; a RUNNING child is resumed on the next tick."""


@register
class ReactiveFallback(_Fallback):
    """Tick children from the first every tick until one succeeds; when an earlier child succeeds
    or runs, a running later child is halted in the same tick."""

    MEMORY = False


@register
class SequenceWithMemory(Control, py_trees.composites.Composite):
    """Like Sequence, but after a failure the next run resumes at the child that failed
    instead of starting over (children that succeeded are not ticked again)."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.resume_index = 0

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        ran = self.resume_index > 0
        for index in range(self.resume_index, len(self.children)):
            child = self.children[index]
            self.current_child = child
            yield from child.tick()
            if child.skipped:
                continue
            ran = True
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
        if ran:
            self.stop(Status.SUCCESS)
        else:
            self.skip()
        yield self


def impossible_counts(ports: dict[str, Binding], names: tuple[str, ...], n_children: int) -> list[str]:
    """For a parallel's check_ports: a count of children given as a literal that no run can reach."""
    problems = []
    for port in names:
        value = ports[port].literal
        if ports[port].key is None and (value == 0 or abs(value) > n_children + (value < 0)):
            problems.append(f"{port} {value} is impossible with {n_children} children")
    return problems


def children_counted(value: int, n_children: int) -> int:
    """A count of children; a negative one counts from the number of children (-1 = all)."""
    return max(n_children + value + 1, 0) if value < 0 else value


class _Parallel(Control, py_trees.composites.Composite):
    """What the parallel nodes share: the children that finished since the node started, and
    count ports (``PORTS``) that cannot ask for more children than there are."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.finished: set[int] = set()

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return impossible_counts(ports, tuple(port.name for port in cls.PORTS), n_children)

    def initialise(self) -> None:
        self.finished.clear()


@register
class Parallel(_Parallel):
    """Tick every unfinished child each tick. SUCCESS once ``success_count`` children succeeded,
    FAILURE once ``failure_count`` failed or success became impossible; the running children
    are then halted. Negative counts count from the number of children (-1 = all)."""

    PORTS = (
        In("success_count", int, -1, "children that must succeed; -1 = all"),
        In("failure_count", int, 1, "failures that fail the node; -1 = all"),
    )

    def _threshold(self, port: str) -> int:
        return children_counted(self.get(port), len(self.children))

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        need_success = self._threshold("success_count")
        need_failure = self._threshold("failure_count")
        skipped = 0
        for index, child in enumerate(self.children):
            if index in self.finished:
                continue
            yield from child.tick()
            skipped += child.skipped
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
        if skipped == len(self.children):
            self.skip()
        else:
            self.status = Status.RUNNING
        yield self

    def _finish(self, status: Status) -> None:
        for child in self.children:
            if child.status == Status.RUNNING:
                child.stop(Status.INVALID)
        self.stop(status)


class _Branches(Control, py_trees.composites.Composite):
    """A condition (the first child), the branch for its SUCCESS and, optionally, the one for
    its FAILURE (without it, FAILURE)."""

    CHILDREN = (2, 3)

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)

    def _tick_condition(self) -> Iterator[Behaviour]:
        """Tick the condition; whether this node's tick ends with it (skipped, or RUNNING)."""
        condition = self.children[0]
        yield from condition.tick()
        if condition.skipped:
            self.skip()
        elif condition.status == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            return False
        return True

    def _halt(self, index: int) -> None:
        if index < len(self.children) and self.children[index].status == Status.RUNNING:
            self.children[index].stop(Status.INVALID)


@register
class IfThenElse(_Branches):
    """Tick the first child; on SUCCESS tick the second, on FAILURE the third (or fail without
    one). A running branch is resumed without ticking the condition again."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name, children)
        self.branch = 0

    def initialise(self) -> None:
        self.branch = 0

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        if self.branch == 0:
            if (yield from self._tick_condition()):
                yield self
                return
            if self.children[0].status == Status.SUCCESS:
                self.branch = 1
            elif len(self.children) == 3:
                self.branch = 2
            else:
                self.stop(Status.FAILURE)
                yield self
                return
        chosen = self.children[self.branch]
        yield from chosen.tick()
        if chosen.status == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            self.branch = 0
            self.end_as(chosen)
        yield self


@register
class WhileDoElse(_Branches):
    """Tick the first child every tick: while it succeeds tick the second, while it fails the
    third (or fail without one); when the condition changes, the branch running is halted."""

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if (yield from self._tick_condition()):
            yield self
            return
        if self.children[0].status == Status.SUCCESS:
            self._halt(2)
            chosen = self.children[1]
        else:
            self._halt(1)
            if len(self.children) == 2:
                self.stop(Status.FAILURE)
                yield self
                return
            chosen = self.children[2]
        yield from chosen.tick()
        if chosen.status == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            self.end_as(chosen)
        yield self


def cases_match(variable: object, case: object) -> bool:
    """BT.CPP's Switch test: the same text, or the same number (an enum name read as its value)."""
    texts = [str(v).lower() if isinstance(v, bool) else str(v) for v in (variable, case)]
    if texts[0] == texts[1]:
        return True
    numbers = []
    for text in texts:
        if text in ENUMS:
            numbers.append(float(ENUMS[text]))
            continue
        try:
            numbers.append(float(text))
        except ValueError:
            return False
    return abs(numbers[0] - numbers[1]) <= EQUAL_TOLERANCE


class _Switch(Control, py_trees.composites.Composite):
    """Tick the child of the first ``case_i`` that ``variable`` matches (the same text, or the
    same number; an enum name is its value), else the last child, the default. A running child
    that another case replaces is halted."""

    CASES = 0

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=children)
        self.running = -1

    def initialise(self) -> None:
        self.running = -1

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        variable = self.get("variable", default=None)
        chosen = self.CASES  # the default
        if variable is not None:
            chosen = next((i for i in range(self.CASES) if cases_match(variable, self.get(f"case_{i + 1}"))), chosen)
        if self.running not in (-1, chosen):
            self.children[self.running].stop(Status.INVALID)
        child = self.children[chosen]
        yield from child.tick()
        if child.status == Status.RUNNING:
            self.running = chosen
            self.status = Status.RUNNING
        else:
            self.running = -1
            self.end_as(child)
        yield self


for _cases in range(2, 7):
    register(
        type(
            f"Switch{_cases}",
            (_Switch,),
            {
                "__doc__": _Switch.__doc__ + f" {_cases} cases and the default: {_cases + 1} children.",
                "__module__": __name__,
                "CASES": _cases,
                "CHILDREN": (_cases + 1, _cases + 1),
                "PORTS": (
                    In("variable", object, doc="the value to match; unset: the default"),
                    *(In(f"case_{i}", object, doc=f"the value of case {i}") for i in range(1, _cases + 1)),
                ),
            },
        )
    )


@register
class ParallelAll(_Parallel):
    """Tick every unfinished child each tick until all have finished; then FAILURE if at least
    ``max_failures`` failed (negative: counted from the number of children), else SUCCESS."""

    PORTS = (In("max_failures", int, 1, "failures that fail the node; -1 = all"),)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        skipped = 0
        for index, child in enumerate(self.children):
            if index not in self.finished:
                yield from child.tick()
                skipped += child.skipped
                if child.status in (Status.SUCCESS, Status.FAILURE):
                    self.finished.add(index)
        if skipped == len(self.children):
            self.skip()
        elif len(self.finished) + skipped < len(self.children):
            self.status = Status.RUNNING
        else:
            threshold = children_counted(self.get("max_failures"), len(self.children))
            failures = sum(child.status == Status.FAILURE for child in self.children)
            self.stop(Status.FAILURE if failures >= threshold else Status.SUCCESS)
        yield self
