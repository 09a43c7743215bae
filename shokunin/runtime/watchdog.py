"""Breaking off a tick that does not return when the run is asked to stop.

A signal or ``--timeout`` is noticed between ticks; a tick that never returns (a Repeat of a
billion cycles, a node looping) would hold the run for ever. The watchdog, a thread of its own,
raises :class:`Stuck` in the runner's thread STUCK_GRACE_S after the run began stopping, unless
the runner disarmed it first.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable

STUCK_GRACE_S = 1.0  # how long a tick may go on after a stop or the deadline before it is broken off


class Stuck(BaseException):
    """Raised in the runner's thread by :class:`Watchdog`: a stop or the deadline came and the
    tick did not return. A BaseException, so that no node's ``except Exception`` holds it."""


class Watchdog:
    """Ends a run whose tick does not return when it is asked to stop (a signal, ``--timeout``):
    STUCK_GRACE_S after ``stopping()`` became true (asked every ``poll_s``), if the runner has
    not disarmed it, it raises :class:`Stuck` in the thread that made it
    (``PyThreadState_SetAsyncExc``). Python code notices it at once; a node blocked inside one
    C call notices it when the call returns. Where it lands inside an import (a slow machine's
    first tick loading the nodes' libraries) it comes out as another exception (``ImportError:
    initialization failed``): ``fired`` says it was Stuck all the same."""

    def __init__(self, stopping: Callable[[], bool], poll_s: float):
        self.stopping = stopping
        self.poll_s = poll_s
        self._target = threading.get_ident()
        self._lock = threading.Lock()
        self._armed = True
        self.fired = False  # it raised Stuck
        self._done = threading.Event()
        threading.Thread(target=self._watch, name="tick-watchdog", daemon=True).start()

    def _watch(self) -> None:
        asked = None
        while not self._done.wait(self.poll_s):
            if asked is None and self.stopping():
                asked = time.monotonic()
            if asked is not None and time.monotonic() - asked > STUCK_GRACE_S:
                with self._lock:
                    if self._armed:
                        ctypes.pythonapi.PyThreadState_SetAsyncExc(
                            ctypes.c_ulong(self._target), ctypes.py_object(Stuck)
                        )
                        self._armed, self.fired = False, True
                return

    def disarm(self) -> None:
        """Called by the runner's thread when its loop is over: nothing more is raised, and a
        raise not yet delivered is taken back."""
        with self._lock:
            self._armed = False
        self._done.set()
        if self.fired:
            ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._target), None)
