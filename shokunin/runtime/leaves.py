"""Generic leaves every tree may use; the control-node tests are written with them.

Where BehaviorTree.CPP has a built-in of the same name (AlwaysSuccess, AlwaysFailure,
SetBlackboard, Sleep, Script, ScriptCondition) the ports are BT.CPP's, so BT.CPP XML using them
runs unchanged.
"""

from __future__ import annotations

import abc

from py_trees.common import Status

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.node import Action, Condition
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.runtime.script import Script as Code


@register
class AlwaysSuccess(Action):
    """Return SUCCESS."""

    def update(self) -> Status:
        return Status.SUCCESS


@register
class AlwaysFailure(Action):
    """Return FAILURE."""

    def update(self) -> Status:
        return Status.FAILURE


@register
class AlwaysRunning(Action):
    """Return RUNNING, forever (until halted)."""

    def update(self) -> Status:
        return Status.RUNNING


class _Delay(Action):
    """RUNNING until a duration, read when the node starts, has passed on the run's clock."""

    def __init__(self, name: str):
        super().__init__(name)
        self.end = 0.0

    @abc.abstractmethod
    def duration_s(self) -> float:
        """How long to stay RUNNING, s."""

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        port = cls.PORTS[0].name
        if ports[port].key is None and ports[port].literal < 0:
            return [f"{port} must not be negative (got {ports[port].literal})"]
        return []

    def initialise(self) -> None:
        self.end = self.context.clock() + self.duration_s()
        self.context.wake_at(self.end)

    def update(self) -> Status:
        return Status.SUCCESS if self.context.clock() >= self.end else Status.RUNNING


@register
class Wait(_Delay):
    """RUNNING until ``seconds`` have passed since the node started, then SUCCESS."""

    PORTS = (In("seconds", float, doc="how long to wait, s"),)

    def duration_s(self) -> float:
        return self.get("seconds")


@register
class Sleep(_Delay):
    """BT.CPP's Sleep: RUNNING until ``msec`` milliseconds have passed, then SUCCESS."""

    PORTS = (In("msec", int, doc="how long to sleep, ms"),)

    def duration_s(self) -> float:
        return self.get("msec") / 1000.0


@register
class SetBlackboard(Action):
    """Write ``value`` into the entry ``output_key`` (a name, subject to SubTree remapping)."""

    PORTS = (
        In("value", object, doc="value to write; a {key} copies another entry"),
        Out("output_key", object, doc="entry to write", bare_key=True),
    )

    def update(self) -> Status:
        self.set("output_key", self.get("value"))
        return Status.SUCCESS


@register
class UnsetBlackboard(Action):
    """Remove the entry ``key`` (a name, subject to SubTree remapping); SUCCESS, set or not."""

    PORTS = (In("key", object, doc="entry to remove", bare_key=True),)

    def update(self) -> Status:
        self._blackboard.remove(self._bindings["key"].key)
        return Status.SUCCESS


@register
class WasEntryUpdated(Condition):
    """SUCCESS when the entry ``entry`` was written since this node last looked (the first look:
    since the run began), FAILURE when not, or when it is not set."""

    PORTS = (In("entry", object, doc="entry to watch", bare_key=True),)

    def __init__(self, name: str):
        super().__init__(name)
        self.seen = 0

    def check(self) -> bool:
        version = self._blackboard.version(self._bindings["entry"].key)
        updated, self.seen = version != self.seen, version
        return updated and version > 0


@register
class Increment(Action):
    """Add ``by`` to the number in entry ``key``; a missing entry counts from 0."""

    PORTS = (
        InOut("key", float, doc="entry holding the number", bare_key=True),
        In("by", float, 1.0, "amount to add"),
    )

    def update(self) -> Status:
        by = self.get("by")
        current = self.get("key", default=0)
        self.set("key", current + int(by) if isinstance(current, int) and by.is_integer() else current + by)
        return Status.SUCCESS


@register
class Log(Action):
    """Write ``message`` to the journal (event ``log``) and the console; SUCCESS."""

    PORTS = (In("message", str, doc="text to log"),)

    def update(self) -> Status:
        self.context.emit("log", node=self.path, message=self.get("message"))
        return Status.SUCCESS


@register
class Script(Action):
    """Run ``code`` (BT.CPP's scripting language, docs/tree-authoring.md): assignments and
    arithmetic on blackboard entries, such as ``count := count + 1``; SUCCESS. A script that
    cannot run (an entry unset or of the wrong type) ends the run with the error."""

    PORTS = (In("code", Code, doc="statements separated by ';'"),)

    def update(self) -> Status:
        self.run_script("code")
        return Status.SUCCESS


@register
class ScriptCondition(Condition):
    """SUCCESS when ``code``'s last statement is true (a number other than 0, a non-empty
    string), such as ``{attempts} < 3 && !{done}``; FAILURE otherwise."""

    PORTS = (In("code", Code, doc="statements separated by ';', the last one tested"),)

    def check(self) -> bool:
        holds = self.run_script("code", test=True)
        self.feedback_message = "" if holds else self._why_not()
        return holds

    def _why_not(self) -> str:
        """What failed, with the entries it read: the run's message names the value."""
        script, entries = self._bindings["code"].literal, self._blackboard.entries
        values = ", ".join(f"{key} = {entries[key]!r}" for key in sorted(script.reads) if key in entries)
        return f"{script.text!r} does not hold" + (f" ({values})" if values else "")


@register
class TestNode(_Delay):
    """A stand-in for a node under test (BT.CPP's TestNode): RUNNING for ``async_delay`` ms,
    then ``return_status``, running ``success_script`` or ``failure_script`` and then
    ``post_script`` as it completes (not when halted)."""

    PORTS = (
        In("async_delay", int, 0, "ms it runs before completing; 0: completes when ticked"),
        In("return_status", str, "SUCCESS", "SUCCESS or FAILURE"),
        In("success_script", Code, None, "a script run when it succeeds"),
        In("failure_script", Code, None, "a script run when it fails"),
        In("post_script", Code, None, "a script run when it completes"),
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return super().check_ports(ports, n_children) + cls.check_choice(ports, "return_status", ("SUCCESS", "FAILURE"))

    def duration_s(self) -> float:
        return self.get("async_delay") / 1000.0

    def update(self) -> Status:
        if super().update() == Status.RUNNING:
            return Status.RUNNING
        status = Status.SUCCESS if self.get("return_status") == "SUCCESS" else Status.FAILURE
        for port in ("success_script" if status == Status.SUCCESS else "failure_script", "post_script"):
            if self._bindings[port].literal is not None:
                self.run_script(port)
        return status
