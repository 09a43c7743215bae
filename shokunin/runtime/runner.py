"""Ticking a tree until it finishes, with the journal, signals, a timeout and exit codes.

The loop ticks at ``tick_hz`` and wakes early when asynchronous work finishes. It ends when the
root returns SUCCESS or FAILURE, when the run times out, when SIGINT/SIGTERM arrives, or when a
node raises (a bug or a fault no tree handled). In every case the tree is halted first, so
running actions stop their work, and a ``result`` event is written before the journal closes.

Around the loop: the events go to :mod:`~shokunin.runtime.sinks` (journal, recording, live view),
a person reads :mod:`~shokunin.runtime.console`, and :mod:`~shokunin.runtime.watchdog` breaks
off a tick that does not return when the run is stopping.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, TextIO

import py_trees
from py_trees.common import Status

from shokunin import lazy
from shokunin.runtime.build import build
from shokunin.runtime.console import Console
from shokunin.runtime.context import DEFAULT_SEED, Resources, RunContext
from shokunin.runtime.errors import DeviceFault
from shokunin.runtime.journal import JournalError
from shokunin.runtime.node import Node
from shokunin.runtime.sinks import Sinks
from shokunin.runtime.tree_spec import TreeSpec
from shokunin.runtime.watchdog import STUCK_GRACE_S, Stuck, Watchdog

# wall s: py_trees' setup of every node, where drivers start or connect; a bound for a device that
# never answers, not for computing (30 s were exceeded starting the embedded cell on a loaded machine)
SETUP_TIMEOUT_S = 120.0
SIGNAL_POLL_S = 0.05  # longest a signal waits to be noticed
LOSS_NOTICE_S = 0.2  # a lost driver's liveliness is noticed within this
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class RunStatus(StrEnum):
    """How a run ended: a string (the journal's ``result`` event and the console print it)."""

    SUCCESS = "SUCCESS"
    SKIPPED = "SKIPPED"  # the root skipped by its pre-condition: not a failure
    FAILURE = "FAILURE"
    FAULT = "FAULT"  # a node raised, a device was lost, or the journal failed
    TIMEOUT = "TIMEOUT"
    INTERRUPTED = "INTERRUPTED"  # by SIGINT or SIGTERM: exit code 128 + signal


EXIT_CODES = {
    RunStatus.SUCCESS: 0,
    RunStatus.SKIPPED: 0,
    RunStatus.FAILURE: 1,
    "BAD_INPUT": 2,  # the CLI's: the tree, its parameters or the scene did not load
    RunStatus.FAULT: 3,
    RunStatus.TIMEOUT: 4,
}


@dataclass
class RunResult:
    status: RunStatus
    duration_s: float
    ticks: int
    message: str = ""
    figures: dict[str, Any] = field(default_factory=dict)
    signal: int = 0  # the signal that interrupted the run, if any

    @property
    def exit_code(self) -> int:
        return 128 + self.signal if self.status == RunStatus.INTERRUPTED else EXIT_CODES[self.status]


def _lost_message(
    lost: list[str], root: Node | None, failed: tuple[str, str] | None = None, reasons: dict[str, str] | None = None
) -> str:
    """``driver lost: arm`` and what was running then: the leaves that are halted, or the leaf
    that failed as the device went (``failed``, when the tree ended on it); a driver whose step
    raised says what (``reasons``: the resources' optional ``lost_reasons``)."""
    running = [n.path for n in root.iterate() if n.status == Status.RUNNING and not n.children] if root else []
    if not running and failed is not None:
        running = [failed[0]]
    reasons = reasons or {}
    names = [f"{name} ({reasons[name]})" if name in reasons else name for name in sorted(set(lost))]
    return f"driver lost: {', '.join(names)}" + (f" while {', '.join(running)} ran" if running else "")


def _failing_node(exc: BaseException) -> str:
    """The path of the deepest shokunin node whose code raised ``exc``."""
    path = ""
    for frame, _ in traceback.walk_tb(exc.__traceback__):
        owner = frame.f_locals.get("self")
        if isinstance(owner, Node) and owner.path:
            path = owner.path
    return path


def run_tree(
    tree: TreeSpec,
    journal_path: str | None = None,
    tick_hz: float = 50.0,
    timeout_s: float | None = None,
    stream: TextIO | None = None,
    resources: Resources | None = None,
    seed: int = DEFAULT_SEED,
    record_path: str | None = None,
    live_port: int | None = None,
) -> RunResult:
    """Run ``tree`` to completion with ``resources`` (devices and models its nodes use; none for
    a tree of generic nodes); never raises for what happens inside the tree. With
    ``record_path``, the run is also recorded as an MCAP file (shokunin.recording): the journal's
    events, every bus message, the tree and what it ran with.

    Raises LoadError only for bad input, before anything has run: the journal or the recording
    cannot be opened, or the live view's port cannot be served. With ``live_port``, a page on
    127.0.0.1 follows the run (shokunin.live). The result's figures are the tree's ``result``
    entries of the blackboard.
    """
    stream = stream if stream is not None else sys.stdout
    context = RunContext(resources, seed=seed)
    console = Console(stream, live=stream.isatty(), clock=context.clock)
    sinks = Sinks.open(tree, context, journal_path, record_path, live_port)
    if sinks.live is not None:
        console.line(f"live view: http://127.0.0.1:{sinks.live.port}/")
    sinks.listen(context)
    context.status_listeners.append(console.status)
    context.event_listeners.append(console.event)
    with _stop_signals() as stop_signal:  # restored last: a second Ctrl-C cannot lose the result
        run = _Run(tree, context, tick_hz, timeout_s, stop_signal)
        try:
            run.loop(sinks, console)
        finally:
            result = run.teardown(sinks)
            sinks.close()
            console.result(result)
    return result


@contextlib.contextmanager
def _stop_signals() -> Iterator[list[int]]:
    """SIGINT and SIGTERM, taken while the run lasts (on the main thread: Python delivers them
    there) and recorded in the list yielded, for the loop to stop on."""
    # The handler only records the signal: taking any lock here (Event.set) can deadlock with the
    # main thread it interrupted. The loop's waits poll in short slices instead.
    stop_signal: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, lambda signum, _frame: stop_signal.append(signum)) for sig in _SIGNALS}
    try:
        yield stop_signal
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class _Run:
    """One run of a tree: ticked until it ends (:meth:`loop`), then torn down (:meth:`teardown`).
    ``status`` and ``message`` say how it ended: a FAULT until the loop says otherwise."""

    def __init__(
        self, tree: TreeSpec, context: RunContext, tick_hz: float, timeout_s: float | None, stop_signal: list[int]
    ):
        self.tree, self.context, self.clock = tree, context, context.clock
        self.timeout_s, self.stop_signal = timeout_s, stop_signal
        self.start = self.clock()
        self.deadline = self.start + timeout_s if timeout_s is not None else math.inf
        self.period = 1.0 / tick_hz
        self.ticks = 0
        self.status, self.message = RunStatus.FAULT, ""
        self.root: Node | None = None
        self.behaviour_tree: py_trees.trees.BehaviourTree | None = None
        self.wall_start = time.monotonic()
        self.watchdog = Watchdog(self.stopping, SIGNAL_POLL_S)
        context.time.join()  # this thread takes part in the run's time (shokunin.runtime.clock)
        context.time.adopt()

    def timed_out(self) -> bool:  # a simulated clock stands still while a tick runs: --timeout bounds wall time too
        return self.clock() >= self.deadline or time.monotonic() - self.wall_start >= self.deadline - self.start

    def stopping(self) -> bool:
        return bool(self.stop_signal) or self.timed_out()

    def stopped(self) -> tuple[RunStatus, str]:
        """INTERRUPTED by the signal that came, else TIMEOUT."""
        if self.stop_signal:
            return RunStatus.INTERRUPTED, f"stopped by {signal.Signals(self.stop_signal[0]).name}"
        return RunStatus.TIMEOUT, f"still running after {self.timeout_s:g} s"

    def lost_message(self, lost: list[str], failed: tuple[str, str] | None = None) -> str:
        return _lost_message(lost, self.root, failed, getattr(self.context.resources, "lost_reasons", None))

    def broken_off(self) -> None:
        """The run ends as it was stopped, its tick broken off by the watchdog."""
        self.status, self.message = self.stopped()
        self.message += f" (a tick did not return within {STUCK_GRACE_S:g} s)"

    def loop(self, sinks: Sinks, console: Console) -> None:
        """Start the tree and tick it until it ends; a node that raised ends it as a FAULT."""
        context = self.context
        try:
            self.status, self.message = self._tick_until_done(sinks, console)
        except Stuck:
            self.broken_off()
        except JournalError as exc:
            self.status, self.message = RunStatus.FAULT, str(exc)
        except DeviceFault as exc:
            node = _failing_node(exc)
            lost = context.resources.lost(LOSS_NOTICE_S)
            self.status, self.message = (
                RunStatus.FAULT,
                self.lost_message(lost) if lost else f"{node + ': ' if node else ''}{exc}",
            )
            context.emit("error", node=node, message=f"{type(exc).__name__}: {exc}")
        except Exception as exc:  # noqa: BLE001 - a node that raised ends the run, reported, not crashed
            if self.watchdog.fired:  # Stuck, turned into another exception where it landed
                self.broken_off()
                return
            node = _failing_node(exc)
            self.status, self.message = RunStatus.FAULT, f"{node + ': ' if node else ''}{type(exc).__name__}: {exc}"
            context.emit("error", node=node, message=f"{type(exc).__name__}: {exc}")

    def _tick_until_done(self, sinks: Sinks, console: Console) -> tuple[RunStatus, str]:
        tree, context, clock = self.tree, self.context, self.clock
        engine = getattr(context.resources, "engine_name", None)
        sinks.note(
            "start",
            tree=tree.id,
            file=str(tree.file),
            params=tree.params,
            seed=context.seed,
            clock=context.time.mode,
            **({"engine": engine} if engine else {}),
        )
        console.line(f"running tree '{tree.id}' ({tree.file.name})")
        lazy.load_all()  # the nodes' libraries, before any thread of theirs starts (shokunin.lazy)
        context.resources.open(context.emit, context.seed)
        self.root = root = build(tree, context)
        self.behaviour_tree = py_trees.trees.BehaviourTree(root)
        self.behaviour_tree.setup(timeout=SETUP_TIMEOUT_S)
        while True:
            tick_start = clock()
            context.wakeup.clear()
            if lost := context.resources.lost(0.0):  # a lost device ends the run: nothing ticks on without it
                return RunStatus.FAULT, self.lost_message(lost)
            self.ticks += 1
            with sinks.batch():
                self.behaviour_tree.tick()
            sinks.check()  # a journal write failed, maybe from another thread: the run stops
            if root.skipped:
                return RunStatus.SKIPPED, "the root was skipped"
            if root.status in (Status.SUCCESS, Status.FAILURE):
                return self._finished(root)
            console.progress(clock() - self.start, self.ticks)
            _wait_for_next_tick(context, tick_start + self.period, self.deadline, self._wait_ends)
            if self.stopping():
                return self.stopped()

    def _wait_ends(self) -> bool:  # a device lost meanwhile ends the wait too: the loop's top ends the run
        return self.stopping() or bool(self.context.resources.lost(0.0))

    def _finished(self, root: Node) -> tuple[RunStatus, str]:
        """The root's SUCCESS or FAILURE; a failure says which node failed and why, and is a
        FAULT when a device went as it failed."""
        context = self.context
        status, message = RunStatus(root.status.name), root.feedback_message
        if status == RunStatus.FAILURE and not message and context.last_failure:
            message = ": ".join(context.last_failure)
        if status == RunStatus.FAILURE and (lost := context.resources.lost(LOSS_NOTICE_S)):
            status, message = RunStatus.FAULT, self.lost_message(lost, context.last_failure)
        return status, message

    def teardown(self, sinks: Sinks) -> RunResult:
        """Halt the tree, shut it down and close the resources, whatever happened before; the
        result, also sent as the ``result`` event."""
        context, status, message = self.context, self.status, self.message
        try:
            self.watchdog.disarm()
        except Stuck:  # it fired just as the loop ended: the run ends as it was ending anyway
            pass
        if self.root is not None and self.root.status == Status.RUNNING:
            try:
                self.root.stop(Status.INVALID)  # halt: running actions stop their work
            except Exception as exc:  # noqa: BLE001
                message += f"; halting failed: {type(exc).__name__}: {exc}"
        if self.behaviour_tree is not None:
            try:
                self.behaviour_tree.shutdown()
            except Exception as exc:  # noqa: BLE001
                message += f"; shutdown failed: {type(exc).__name__}: {exc}"
        context.time.leave()
        lost = context.resources.lost(0.0) if status == RunStatus.FAULT else []
        try:
            context.resources.close()
        except Exception as exc:  # noqa: BLE001
            message += f"; closing the resources failed: {type(exc).__name__}: {exc}"
        duration = self.clock() - self.start
        signum = self.stop_signal[0] if self.stop_signal else 0
        result = RunResult(status, duration, self.ticks, message, _figures(self.tree, context), signum)
        fixed = {
            "status": status,
            "duration_s": round(duration, 6),
            **({"wall_s": round(time.monotonic() - self.wall_start, 3)} if context.time.mode != "wall" else {}),
            "ticks": self.ticks,
            **({"lost": sorted(set(lost))} if lost else {}),
        }
        sinks.note("result", **{**result.figures, **fixed, **({"message": message} if message else {})})
        return result


def _figures(tree: TreeSpec, context: RunContext) -> dict[str, Any]:
    """The tree's ``result`` entries, as the nodes left them: a mapping's items, or the entry
    itself under its name."""
    figures: dict[str, Any] = {}
    for key in tree.result:
        if context.blackboard.has(key):
            value = context.blackboard.read(key)
            figures.update(value if isinstance(value, dict) else {key: value})
    return figures


def _wait_for_next_tick(context: RunContext, next_tick: float, deadline: float, stopping: Callable[[], bool]) -> None:
    """Sleep until the next tick is due, a node's deadline comes, async work finishes or the run
    is stopping, on the run's clock; then until the work woken meanwhile is idle (Clock.quiesce)."""
    now = context.clock()
    context.wake_times = [t for t in context.wake_times if t > now]
    wake = min([next_tick, deadline, *context.wake_times])
    while not stopping():
        if context.clock() >= wake or context.wakeup.is_set():
            if context.time.quiesce(poll_s=SIGNAL_POLL_S):
                return
        else:
            context.time.sleep_until(wake, context.wakeup, poll_s=SIGNAL_POLL_S)
