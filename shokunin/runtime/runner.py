"""Ticking a tree until it finishes, with the journal, signals, a timeout and exit codes.

The loop ticks at ``tick_hz`` and wakes early when asynchronous work finishes. It ends when the
root returns SUCCESS or FAILURE, when the run times out, when SIGINT/SIGTERM arrives, or when a
node raises (a bug or a fault no tree handled). In every case the tree is halted first, so
running actions stop their work, and a ``result`` event is written before the journal closes.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import py_trees
from py_trees.common import Status

from shokunin import lazy
from shokunin.runtime.build import build
from shokunin.runtime.context import DEFAULT_SEED, Resources, RunContext
from shokunin.runtime.errors import DeviceFault, LoadError
from shokunin.runtime.journal import Journal, JournalError
from shokunin.runtime.loader import TreeSpec
from shokunin.runtime.node import Node

# wall s: py_trees' setup of every node, where drivers start or connect; a bound for a device that
# never answers, not for computing (30 s were exceeded starting the embedded cell on a loaded machine)
SETUP_TIMEOUT_S = 120.0
SIGNAL_POLL_S = 0.05  # longest a signal waits to be noticed
STUCK_GRACE_S = 1.0  # how long a tick may go on after a stop or the deadline before it is broken off
LOSS_NOTICE_S = 0.2  # a lost driver's liveliness is noticed within this
# INTERRUPTED: 128 + signal; SKIPPED (the root skipped by its pre-condition) is not a failure
EXIT_CODES = {"SUCCESS": 0, "SKIPPED": 0, "FAILURE": 1, "BAD_INPUT": 2, "FAULT": 3, "TIMEOUT": 4}
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class RunResult:
    status: str  # SUCCESS, FAILURE, TIMEOUT, FAULT, INTERRUPTED or SKIPPED (the root's pre-condition)
    duration_s: float
    ticks: int
    message: str = ""
    figures: dict[str, Any] = field(default_factory=dict)
    signal: int = 0  # the signal that interrupted the run, if any

    @property
    def exit_code(self) -> int:
        return 128 + self.signal if self.status == "INTERRUPTED" else EXIT_CODES[self.status]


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


UNITS = {"_mm": "mm", "_m": "m", "_s": "s", "_n": "N", "_deg": "°", "_hz": "Hz"}  # figure name suffix -> unit
PIPED_PROGRESS_S = 1.0  # without a terminal, a line for a leaf that starts at most this often


def figure_line(name: str, value: Any) -> str:
    """A result figure for a person: its name, value and the unit its name ends with."""
    for suffix, unit in UNITS.items():
        if name.endswith(suffix):
            return f"  {name.removesuffix(suffix)}: {value} {unit}"
    return f"  {name}: {value}"


def _short(path: str) -> str:
    """A node path for a progress line: the node and its parent."""
    return "/".join(path.split("/")[-2:])


class Console:
    """Run output for a person: plain lines, plus a live status line on a terminal; without a
    terminal, a line when a leaf starts (at most one every PIPED_PROGRESS_S)."""

    def __init__(self, stream: TextIO, live: bool, clock=time.monotonic):
        self.stream = stream
        self.live = live
        self.clock, self.started = clock, clock()
        self.width = shutil.get_terminal_size().columns if live else 0
        self.running: dict[str, None] = {}
        self.last_draw = 0.0
        self.last_line = -math.inf
        self.drawn = False

    def line(self, text: str) -> None:
        if self.drawn:
            self.stream.write("\r\033[K")
            self.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def status(self, node: Node, status: Status) -> None:
        if status == Status.RUNNING and not node.children:
            self.running[node.path] = None
            elapsed = self.clock() - self.started
            if not self.live and node.path and elapsed - self.last_line >= PIPED_PROGRESS_S:
                self.last_line = elapsed
                self.line(f"{elapsed:7.1f} s  {_short(node.path)}")
        else:
            self.running.pop(node.path, None)

    def event(self, event: str, at: float | None = None, **fields: Any) -> None:
        if event == "log":
            self.line(f"{fields['node']}: {fields['message']}")
        elif event in ("fault", "recovery", "error"):
            details = " ".join(f"{k}={v}" for k, v in fields.items())
            self.line(f"{event}: {details}")

    def progress(self, elapsed: float, ticks: int) -> None:
        now = time.monotonic()
        if not self.live or now - self.last_draw < 0.1:
            return
        self.last_draw = now
        running = ", ".join(_short(path) for path in list(self.running)[-2:]) or "-"
        self.stream.write(f"\r\033[K{elapsed:7.1f} s  tick {ticks}  running: {running}"[: max(self.width - 1, 20)])
        self.stream.flush()
        self.drawn = True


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
    try:
        journal = Journal(journal_path, clock=context.clock) if journal_path else None
    except OSError as exc:
        raise LoadError.single(f"--journal {journal_path}", f"cannot write the journal: {exc.strerror}") from None
    recording = live = None
    try:
        recording = _recording(record_path, tree, context) if record_path else None
        live = _live(live_port, context) if live_port is not None else None
    except LoadError:  # nothing has run: what was opened is closed again
        for opened in (journal, recording):
            if opened is not None:
                opened.close()
        raise
    others = [sink.event for sink in (recording, live) if sink is not None]  # besides the journal
    sinks = ([journal.write] if journal is not None else []) + others
    if live is not None:
        console.line(f"live view: http://127.0.0.1:{live.port}/")

    def note(event: str, /, **fields: Any) -> None:
        """A journal event, to the journal, the recording and the live view."""
        for sink in sinks:
            sink(event, **fields)

    if sinks:

        def journal_status(node: Node, status: Status) -> None:
            if status == Status.FAILURE and node.feedback_message:
                note("status", node=node.path, status=status.name, message=node.feedback_message)
                return
            if journal is not None:
                journal.status(node.path, status.name)
            for sink in others:
                sink("status", node=node.path, status=status.name)

        context.status_listeners.append(journal_status)
        context.event_listeners.append(note)
    context.status_listeners.append(console.status)
    context.event_listeners.append(console.event)

    # The handler only records the signal: taking any lock here (Event.set) can deadlock with the
    # main thread it interrupted. The wait below polls in short slices instead.
    stop_signal: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, lambda signum, _frame: stop_signal.append(signum)) for sig in _SIGNALS}

    clock = context.clock
    start = clock()
    deadline = start + timeout_s if timeout_s is not None else math.inf
    period = 1.0 / tick_hz
    ticks = 0
    status, message = "FAULT", ""
    root = None
    behaviour_tree = None
    wall_start = time.monotonic()

    def timed_out() -> bool:  # a simulated clock stands still while a tick runs: --timeout bounds wall time too
        return clock() >= deadline or time.monotonic() - wall_start >= deadline - start

    def device_lost() -> bool:
        return bool(context.resources.lost(0.0))

    def lost_message(lost: list[str], failed: tuple[str, str] | None = None) -> str:
        return _lost_message(lost, root, failed, getattr(context.resources, "lost_reasons", None))

    watchdog = _Watchdog(lambda: bool(stop_signal) or timed_out())
    context.time.join()  # this thread takes part in the run's time (shokunin.runtime.clock)
    context.time.adopt()
    try:
        if sinks:
            note("start", tree=tree.id, file=str(tree.file), params=tree.params, seed=seed, clock=context.time.mode)
        console.line(f"running tree '{tree.id}' ({tree.file.name})")
        lazy.load_all()  # the nodes' libraries, before any thread of theirs starts (shokunin.lazy)
        context.resources.open(context.emit, seed)
        root = build(tree, context)
        behaviour_tree = py_trees.trees.BehaviourTree(root)
        behaviour_tree.setup(timeout=SETUP_TIMEOUT_S)
        while True:
            tick_start = clock()
            context.wakeup.clear()
            if lost := context.resources.lost(0.0):  # a lost device ends the run: nothing ticks on without it
                status, message = "FAULT", lost_message(lost)
                break
            ticks += 1
            with journal.batch() if journal is not None else contextlib.nullcontext():  # a tick's events, one write
                behaviour_tree.tick()
            if journal is not None and journal.error is not None:  # written from another thread: the run stops
                raise journal.error
            if root.skipped:
                status, message = "SKIPPED", "the root was skipped"
                break
            if root.status in (Status.SUCCESS, Status.FAILURE):
                status, message = root.status.name, root.feedback_message
                if status == "FAILURE" and not message and context.last_failure:  # say which node failed, and why
                    message = ": ".join(context.last_failure)
                if status == "FAILURE" and (lost := context.resources.lost(LOSS_NOTICE_S)):
                    status, message = "FAULT", lost_message(lost, context.last_failure)
                break
            console.progress(clock() - start, ticks)
            _wait_for_next_tick(  # a device lost meanwhile ends the wait: the loop's top ends the run
                context, tick_start + period, deadline, lambda: bool(stop_signal) or timed_out() or device_lost()
            )
            if stop_signal:
                status, message = "INTERRUPTED", f"stopped by {signal.Signals(stop_signal[0]).name}"
                break
            if timed_out():
                status, message = "TIMEOUT", f"still running after {timeout_s:g} s"
                break
    except _Stuck:
        status, message = (
            ("INTERRUPTED", f"stopped by {signal.Signals(stop_signal[0]).name}")
            if stop_signal
            else ("TIMEOUT", f"still running after {timeout_s:g} s")
        )
        message += f" (a tick did not return within {STUCK_GRACE_S:g} s)"
    except JournalError as exc:
        status, message = "FAULT", str(exc)
    except DeviceFault as exc:
        node = _failing_node(exc)
        lost = context.resources.lost(LOSS_NOTICE_S)
        status, message = "FAULT", lost_message(lost) if lost else f"{node + ': ' if node else ''}{exc}"
        context.emit("error", node=node, message=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # noqa: BLE001 - a node that raised ends the run, reported, not crashed
        node = _failing_node(exc)
        status, message = "FAULT", f"{node + ': ' if node else ''}{type(exc).__name__}: {exc}"
        context.emit("error", node=node, message=f"{type(exc).__name__}: {exc}")
    finally:
        try:
            watchdog.disarm()
        except _Stuck:  # it fired just as the loop ended: the run ends as it was ending anyway
            pass
        if root is not None and root.status == Status.RUNNING:
            try:
                root.stop(Status.INVALID)  # halt: running actions stop their work
            except Exception as exc:  # noqa: BLE001
                message += f"; halting failed: {type(exc).__name__}: {exc}"
        if behaviour_tree is not None:
            try:
                behaviour_tree.shutdown()
            except Exception as exc:  # noqa: BLE001
                message += f"; shutdown failed: {type(exc).__name__}: {exc}"
        context.time.leave()
        lost = context.resources.lost(0.0) if status == "FAULT" else []
        try:
            context.resources.close()
        except Exception as exc:  # noqa: BLE001
            message += f"; closing the resources failed: {type(exc).__name__}: {exc}"
        duration = clock() - start
        result = RunResult(
            status, duration, ticks, message, _figures(tree, context), stop_signal[0] if stop_signal else 0
        )
        if sinks:
            fixed = {
                "status": status,
                "duration_s": round(duration, 6),
                **({"wall_s": round(time.monotonic() - wall_start, 3)} if context.time.mode != "wall" else {}),
                "ticks": ticks,
                **({"lost": sorted(set(lost))} if lost else {}),
            }
            note("result", **{**result.figures, **fixed, **({"message": message} if message else {})})
        if journal is not None:
            journal.close()
        if recording is not None:
            recording.close()
        if live is not None:
            live.close()
        console.line(f"result: {status} in {duration:.2f} s ({ticks} ticks){' - ' + message if message else ''}")
        for name, value in result.figures.items():
            console.line(figure_line(name, value))
        for sig, handler in previous.items():  # restored last: a second Ctrl-C cannot lose the result
            signal.signal(sig, handler)
    return result


def _live(port: int, context: RunContext):
    """The live view on 127.0.0.1:``port``, told the bus's messages of the resources'."""
    from shokunin.live import LiveView

    try:
        live = LiveView(port, context.clock)
    except OSError as exc:
        raise LoadError.single(f"--live {port}", f"cannot serve the live view: {exc.strerror}") from None
    if hasattr(context.resources, "tap"):
        context.resources.tap(live.message)
    return live


def _recording(path: str, tree: TreeSpec, context: RunContext):
    """The run's MCAP recording at ``path``: the tree's YAML and BT.CPP XML attached, what it
    runs with as metadata, and every bus message of the resources' from when their bus opens."""
    from shokunin.recording import Recording
    from shokunin.runtime.btcpp_xml import to_xml

    try:
        recording = Recording(path, context.clock)
    except OSError as exc:
        raise LoadError.single(f"--record {path}", f"cannot write the recording: {exc.strerror}") from None
    if tree.file.is_file():
        recording.attach(tree.file.name, "application/yaml", tree.file.read_bytes())
    try:
        recording.attach(f"{tree.id}.xml", "application/xml", to_xml(tree).encode())
    except Exception as exc:  # noqa: BLE001 - a tree BT.CPP cannot hold is recorded without its XML
        recording.metadata("btcpp_xml", {"missing": f"{type(exc).__name__}: {exc}"})
    resources = context.resources
    faults = getattr(resources, "faults", None)
    recording.metadata(
        "run",
        {
            "tree": tree.id,
            "params": tree.params,
            "seed": context.seed,
            "scene": getattr(resources, "scene_name", None),
            "faults": [repr(fault) for fault in faults.faults] if faults is not None else [],
        },
    )
    if hasattr(resources, "record"):  # a robot cell: its bus, both ways
        resources.record(recording)
    return recording


def _figures(tree: TreeSpec, context: RunContext) -> dict[str, Any]:
    """The tree's ``result`` entries, as the nodes left them: a mapping's items, or the entry
    itself under its name."""
    figures: dict[str, Any] = {}
    for key in tree.result:
        if context.blackboard.has(key):
            value = context.blackboard.read(key)
            figures.update(value if isinstance(value, dict) else {key: value})
    return figures


class _Stuck(BaseException):
    """Raised in the runner's thread by :class:`_Watchdog`: a stop or the deadline came and the
    tick did not return. A BaseException, so that no node's ``except Exception`` holds it."""


class _Watchdog:
    """Ends a run whose tick does not return when it is asked to stop (a signal, ``--timeout``):
    a Repeat of a billion cycles, a node looping. STUCK_GRACE_S after ``stopping()`` became true,
    if the runner has not disarmed it, it raises :class:`_Stuck` in the runner's thread
    (``PyThreadState_SetAsyncExc``). Python code notices it at once; a node blocked inside one
    C call notices it when the call returns."""

    def __init__(self, stopping: Callable[[], bool]):
        self.stopping = stopping
        self._target = threading.get_ident()
        self._lock = threading.Lock()
        self._armed = True
        self._done = threading.Event()
        threading.Thread(target=self._watch, name="tick-watchdog", daemon=True).start()

    def _watch(self) -> None:
        asked = None
        while not self._done.wait(SIGNAL_POLL_S):
            if asked is None and self.stopping():
                asked = time.monotonic()
            if asked is not None and time.monotonic() - asked > STUCK_GRACE_S:
                with self._lock:
                    if self._armed:
                        ctypes.pythonapi.PyThreadState_SetAsyncExc(
                            ctypes.c_ulong(self._target), ctypes.py_object(_Stuck)
                        )
                        self._armed = False
                return

    def disarm(self) -> None:
        """Called by the runner's thread when its loop is over: nothing more is raised, and a
        raise not yet delivered is taken back."""
        with self._lock:
            fired, self._armed = not self._armed, False
        self._done.set()
        if fired:
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._target), None)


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
