"""Actions whose work takes longer than a tick: planning, motion, capture.

The tick thread must never block, so an :class:`AsyncAction` reads its inputs on the tick thread,
hands them to :meth:`AsyncAction.work` on a worker thread and returns RUNNING until the work is
done; its outputs are written back on the tick thread by :meth:`AsyncAction.finish`, so the
blackboard is only ever touched by one thread. Halting sets the work's ``cancel`` event and
waits for the work to return: when ``halt`` returns, the work has stopped. Work checks ``cancel``
between steps (the planners take ``cancelled=cancel.is_set``); a long computation that cannot (a
library's optimizer) runs inside :func:`stoppable`, where the halt breaks it off at once. An
exception in the work becomes FAILURE with its message in the journal; the runner never dies of it. A
:class:`~shokunin.runtime.errors.DeviceFault` is raised again on the tick thread instead: no
Fallback tries around a lost device, the run ends.
"""

from __future__ import annotations

import abc
import contextlib
import ctypes
import math
import threading
from collections.abc import Iterator
from typing import Any

from py_trees.common import Status

from shokunin.runtime.clock import Clock, Event
from shokunin.runtime.errors import DeviceFault
from shokunin.runtime.node import Action


class Cancelled(BaseException):
    """Raised in halted work inside :func:`stoppable`. A BaseException, so that no library's
    ``except Exception`` holds it."""


_worker = threading.local()  # .run: the run a worker thread does


class _Run:
    """One run of the work: its thread, its cancel and finished events (on the run's clock), and
    where its outcome lands.

    Each run has its own, so a worker that outlived a halt can only ever report to its own run.
    """

    def __init__(self, clock: Clock) -> None:
        self.cancel = clock.event()
        self.finished = clock.event()
        self.outcome: tuple[bool, Any] | None = None
        self.updated = False  # whether the tick that started it (which never sees its outcome) is over
        self.thread: threading.Thread | None = None
        self.lock = threading.Lock()  # guards the two below: the halt's raise lands only inside stoppable
        self.stoppable = False
        self.interrupted = False

    def interrupt(self) -> None:
        """Raise :class:`Cancelled` in the work, if it is inside :func:`stoppable`."""
        with self.lock:
            if self.stoppable and not self.interrupted:
                self.interrupted = True
                _raise_in(self.thread.ident, Cancelled)


def _raise_in(thread: int, exception: type[BaseException] | None) -> None:
    """Raise ``exception`` in ``thread`` at its next Python instruction (None: take back one not
    yet raised)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread), exception and ctypes.py_object(exception))


@contextlib.contextmanager
def stoppable() -> Iterator[None]:
    """A block of an :class:`AsyncAction`'s work that a halt breaks off at once, raising
    :class:`Cancelled` in it: long computation that cannot check ``cancel`` (a library's loop).
    Only for code that holds no lock, moves nothing and leaves nothing half made that outlives
    the work: the exception may come between any two of its Python instructions (or when a C
    call it is in returns). Outside a worker thread it does nothing."""
    run = getattr(_worker, "run", None)
    if run is None:
        yield
        return
    with run.lock:
        if run.cancel.is_set():
            raise Cancelled
        run.stoppable = True
    try:
        yield
    finally:
        with run.lock:
            run.stoppable = False
        if run.interrupted:
            _raise_in(threading.get_ident(), None)  # a raise that came as the block ended: not after it


class AsyncAction(Action):
    """Base of long-running actions; subclasses implement :meth:`work` (and maybe :meth:`finish`)."""

    HALT_TIMEOUT_S = 5.0  # work that ignores ``cancel`` longer than this is reported in the journal

    def __init__(self, name: str):
        super().__init__(name)
        self._run: _Run | None = None

    @abc.abstractmethod
    def work(self, inputs: dict[str, Any], cancel: Event) -> Any:
        """Do the work on a worker thread and return its result.

        ``inputs`` holds every input port's value. Check ``cancel`` often (or wait on it,
        ``cancel.wait(s)``, instead of sleeping: it waits on the run's clock) and return soon
        after it is set. Do not touch the blackboard here.
        """

    def finish(self, result: Any) -> Status:
        """Turn the work's result into a status on the tick thread, writing outputs.

        By default ``False`` is FAILURE, a dict is written to the output ports of its keys, and
        anything else is SUCCESS.
        """
        if result is False:
            return Status.FAILURE
        if isinstance(result, dict):
            for port, value in result.items():
                self.set(port, value)
        return Status.SUCCESS

    def initialise(self) -> None:
        self.feedback_message = ""
        inputs = {port.name: self.get(port.name) for port in self.PORTS if port.reads}
        run = self._run = _Run(self.context.time)
        run.thread = threading.Thread(target=self._work, args=(run, inputs), name=self.path, daemon=True)
        self.context.time.join()  # counted from now: the clock waits for the work to start
        run.thread.start()

    def _work(self, run: _Run, inputs: dict[str, Any]) -> None:
        self.context.time.adopt()
        _worker.run = run
        outcome: tuple[bool, Any] = (False, RuntimeError("work ended without a result"))
        try:
            outcome = (True, self.work(inputs, run.cancel))
        except BaseException as exc:  # noqa: BLE001 - whatever ends the work is the action's FAILURE
            outcome = (False, exc)
        finally:
            run.outcome = outcome
            self.context.wakeup.set()
            run.finished.set()
            self.context.time.leave()

    def update(self) -> Status:
        run = self._run
        if run is not None and not run.updated:  # quick work is seen done a tick later, never sooner by chance
            run.updated = True
            return Status.RUNNING
        if run is None or run.outcome is None:
            return Status.RUNNING
        ok, value = run.outcome
        if not ok and isinstance(value, DeviceFault):
            raise value
        if not ok and (lost := self.context.resources.lost(0.0)):  # whatever it says, a device went
            raise DeviceFault(lost[0], f"lost while {self.path} ran ({type(value).__name__}: {value})") from value
        if not ok:
            self.feedback_message = f"{type(value).__name__}: {value}"
            return Status.FAILURE
        return self.finish(value)

    def terminate(self, new_status: Status) -> None:
        run, self._run = self._run, None
        if new_status == Status.INVALID and run is not None and not run.finished.is_set():
            run.cancel.set()
            run.interrupt()
            # waiting on the run's clock, so that the work can still move the arm (and stop it);
            # a bound in wall time all the same, as the work may ignore ``cancel``
            self.context.time.sleep_until(math.inf, run.finished, poll_s=self.HALT_TIMEOUT_S)
            if not run.finished.is_set():
                self.context.emit(
                    "error", node=self.path, message=f"work still running {self.HALT_TIMEOUT_S} s after halt"
                )
