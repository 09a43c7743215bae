"""Decorator nodes: one child, and a rule that changes how it runs or what it returns.

Semantics are BehaviorTree.CPP v4's. Where py_trees differs, the node is written here:

- ``Retry`` and ``Repeat`` re-run the child within the same tick, as BT.CPP does (py_trees'
  ``Retry``/``Repeat`` return RUNNING between attempts and count differently). With ``-1``
  (forever) one attempt is made per tick, so a child that always fails at once cannot hang the
  runner inside a single tick.
- ``Timeout`` takes seconds (BT.CPP XML's ``msec`` is converted on import) and halts its child.
- A skipped child (SKIPPED, a pre-condition's) skips its decorator; ``Loop`` goes on to the next
  item instead.

``Inverter``, ``ForceSuccess`` and ``ForceFailure`` are py_trees' ``Inverter``,
``FailureIsSuccess`` and ``SuccessIsFailure``, which already match BT.CPP.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import ClassVar

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.errors import PortError
from shokunin.runtime.node import Node
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.runtime.script import Script


class Decorator(Node):
    """Mixin of decorator nodes: exactly one child. Its tick is py_trees' ``Decorator.tick``
    (for the decorators that are py_trees' classes) with SKIPPED passed on: a decorator whose
    child was skipped is skipped."""

    KIND = "decorator"
    CHILDREN = (1, 1)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        yield from self.decorated.tick()
        if self.decorated.skipped:
            self.skip()
        else:
            new_status = self.update()
            if new_status != Status.RUNNING:
                self.stop(new_status)
            self.status = new_status
        yield self


class _OwnTick(Decorator, py_trees.decorators.Decorator):
    """Base of decorators whose ``tick`` decides the status itself (py_trees' Decorator calls
    ``update`` after one child tick, which cannot express a re-run or a deadline)."""

    def update(self) -> Status:
        return self.status

    def tick_child(self) -> Iterator[Behaviour]:
        """Tick the child and take its result: RUNNING, or end as it ended (SKIPPED included)."""
        yield from self.decorated.tick()
        if self.decorated.status == Status.RUNNING:
            self.status = Status.RUNNING
        else:
            self.end_as(self.decorated)


def _count_problems(ports: dict[str, Binding], port: str) -> list[str]:
    value = ports[port].literal
    if ports[port].key is None and value < -1:
        return [f"{port} must be 0 or more, or -1 for forever (got {value})"]
    return []


class _RunAgain(_OwnTick):
    """Shared loop of Retry and Repeat: re-run the child while it returns ``again_on``."""

    again_on: Status
    count_port: str

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.runs = 0
        self.limit = 0

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return _count_problems(ports, cls.count_port)

    def initialise(self) -> None:
        self.runs = 0
        self.limit = self.get(self.count_port)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        if self.limit == 0:  # as BT.CPP: no run at all, and the result a last run would have had
            self.stop(self.again_on)
            yield self
            return
        while True:
            yield from self.decorated.tick()
            result = self.decorated.status
            if self.decorated.skipped:
                self.skip()
                break
            if result == Status.RUNNING:
                self.status = Status.RUNNING
                break
            if result != self.again_on:
                self.stop(result)
                break
            self.runs += 1
            if self.limit != -1 and self.runs >= self.limit:
                self.stop(result)
                break
            self.decorated.stop(Status.INVALID)  # BT.CPP resets the child between runs
            if self.limit == -1:  # forever: one run per tick
                self.status = Status.RUNNING
                break
        yield self


@register
class Retry(_RunAgain):
    """Run the child again when it fails, up to ``num_attempts`` runs in all (-1: forever);
    SUCCESS as soon as it succeeds, FAILURE when the attempts are used up."""

    PORTS = (In("num_attempts", int, doc="runs in all, the first included; -1 = forever; 0 = fail at once"),)
    again_on = Status.FAILURE
    count_port = "num_attempts"


@register
class Repeat(_RunAgain):
    """Run the child again when it succeeds, ``num_cycles`` times in all (-1: forever);
    FAILURE as soon as it fails."""

    PORTS = (In("num_cycles", int, doc="successful runs in all; -1 = forever; 0 = succeed at once"),)
    again_on = Status.SUCCESS
    count_port = "num_cycles"


@register
class Loop(_OwnTick):
    """Run the child once for each of ``items`` in order, the item in ``value`` and its place in
    ``index``; SUCCESS when the child has succeeded for every item (at once for none). A failure
    fails the loop and keeps its place: run again, it resumes at the item that failed (a regrasp
    goes on with the stroke it interrupted). BT.CPP's ``LoopNode``, with memory."""

    PORTS = (
        In("items", list, doc="the items, in order"),
        Out("value", object, doc="the item the child runs for"),
        Out("index", int, doc="its place in items, from 0"),
    )

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.next = 0

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        items = self.get("items")
        while True:
            if self.next >= len(items):
                self.next = 0
                self.stop(Status.SUCCESS)
                break
            if self.decorated.status != Status.RUNNING:
                self.set("value", items[self.next])
                self.set("index", self.next)
            yield from self.decorated.tick()
            result = self.decorated.status
            if result == Status.RUNNING:
                self.status = Status.RUNNING
                break
            if result == Status.FAILURE:
                self.stop(Status.FAILURE)
                break
            self.next += 1
            self.decorated.stop(Status.INVALID)
        yield self


@register
class Timeout(_OwnTick):
    """Halt the child and fail when it has been running for ``seconds``."""

    PORTS = (In("seconds", float, doc="longest time the child may run, s"),)

    FAILS_ON_ITS_OWN = True  # the time ran out

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.deadline = 0.0

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        seconds = ports["seconds"]
        if seconds.key is None and seconds.literal <= 0:
            return [f"seconds must be positive (got {seconds.literal})"]
        return []

    def initialise(self) -> None:
        self.feedback_message = ""
        self.deadline = self.context.clock() + self.get("seconds")
        self.context.wake_at(self.deadline)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        if self.context.clock() >= self.deadline:
            self.feedback_message = f"timed out after {self.get('seconds'):g} s"
            self.stop(Status.FAILURE)  # py_trees' Decorator.stop halts the running child
        else:
            yield from self.tick_child()
        yield self


PRECONDITION_ELSE = ("SUCCESS", "FAILURE", "RUNNING", "SKIPPED")


@register
class Precondition(_OwnTick):
    """Tick the child when the script ``if`` holds as it starts; while the child runs the script
    is not checked again. When it does not hold, return ``else`` without ticking the child. (BT.CPP
    keeps "started" across a halt; here a halted child is checked again when next started.)"""

    PORTS = (
        In("if", Script, doc="the condition, a script"),
        In("else", str, "FAILURE", "status when it does not hold: SUCCESS, FAILURE, RUNNING or SKIPPED"),
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return cls.check_choice(ports, "else", PRECONDITION_ELSE)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.decorated.status != Status.RUNNING and not self.run_script("if", test=True):
            verdict = self.get("else")
            if verdict not in PRECONDITION_ELSE:
                raise PortError(f"{self.path}: else {verdict!r} is not one of {', '.join(PRECONDITION_ELSE)}")
            if verdict == "SKIPPED":
                self.skip()
            elif verdict == "RUNNING":
                self.status = Status.RUNNING
            else:
                self.stop(Status[verdict])
        else:
            yield from self.tick_child()
        yield self


@register
class KeepRunningUntilFailure(_OwnTick):
    """Run the child again each time it succeeds, returning RUNNING; FAILURE when it fails."""

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        yield from self.decorated.tick()
        if self.decorated.skipped:
            self.skip()
        elif self.decorated.status == Status.FAILURE:
            self.stop(Status.FAILURE)
        else:
            self.status = Status.RUNNING  # a success starts the child afresh on the next tick
        yield self


@register
class Delay(_OwnTick):
    """RUNNING for ``delay_msec`` after it starts, on the run's clock; then tick the child and
    return what it returns."""

    PORTS = (In("delay_msec", int, doc="how long to wait before the child, ms"),)

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.end = 0.0

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return cls.check_range(ports, "delay_msec", 0)

    def initialise(self) -> None:
        self.end = self.context.clock() + self.get("delay_msec") / 1000.0
        self.context.wake_at(self.end)

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.status != Status.RUNNING:
            self.initialise()
        if self.context.clock() < self.end:
            self.status = Status.RUNNING
        else:
            yield from self.tick_child()
        yield self


class _UnlessUpdated(_OwnTick):
    """Tick the child only when the entry ``entry`` was written since the last look; a child
    started runs on without looking again. Otherwise SKIPPED or RUNNING (``NOT_UPDATED``)."""

    PORTS = (In("entry", object, doc="entry to watch", bare_key=True),)
    NOT_UPDATED: ClassVar[str] = "SKIPPED"

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.seen = 0

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.decorated.status != Status.RUNNING:
            version = self._blackboard.version(self._bindings["entry"].key)
            updated, self.seen = version != self.seen and version > 0, version
            if not updated:
                if self.NOT_UPDATED == "SKIPPED":
                    self.skip()
                else:
                    self.status = Status.RUNNING
                yield self
                return
        yield from self.tick_child()
        yield self


@register
class SkipUnlessUpdated(_UnlessUpdated):
    """Tick the child when the entry ``entry`` was written since the last look; SKIPPED when not."""


@register
class WaitValueUpdate(_UnlessUpdated):
    """Tick the child when the entry ``entry`` was written since the last look; RUNNING until then."""

    NOT_UPDATED = "RUNNING"


@register
class Inverter(Decorator, py_trees.decorators.Inverter):
    """SUCCESS becomes FAILURE and FAILURE becomes SUCCESS; RUNNING passes through."""

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)


@register
class ForceSuccess(Decorator, py_trees.decorators.FailureIsSuccess):
    """SUCCESS whenever the child finishes; RUNNING passes through."""

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)


@register
class ForceFailure(Decorator, py_trees.decorators.SuccessIsFailure):
    """FAILURE whenever the child finishes; RUNNING passes through."""

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)


@register
class RunOnce(_OwnTick):
    """Run the child to completion once; afterwards be SKIPPED (``then_skip``) or return the
    status the child finished with."""

    PORTS = (In("then_skip", bool, True, "after the first run, be SKIPPED instead of repeating the result"),)

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)
        self.result: Status | None = None

    def tick(self) -> Iterator[Behaviour]:
        self.skipped = False
        if self.result is not None:
            if self.get("then_skip"):
                self.skip()
            else:
                self.stop(self.result)
        else:
            yield from self.decorated.tick()
            if self.decorated.skipped:
                self.skip()
            elif self.decorated.status == Status.RUNNING:
                self.status = Status.RUNNING
            else:
                self.result = self.decorated.status
                self.stop(self.result)
        yield self


@register
class SubTree(Decorator, py_trees.decorators.Decorator):
    """An instance of a tree defined elsewhere (``id`` or ``file``), with its own blackboard
    scope; remapped entries are the parent's, literal remaps set the subtree's entries once,
    when the tree is built."""

    KIND = "subtree"

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)

    def update(self) -> Status:
        return self.decorated.status
