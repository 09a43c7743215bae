"""The run's clock: wall time, or the simulated time of an embedded cell (docs/running.md#clock).

Everything in a run that waits for time to pass — the runner between ticks, ``Wait``,
``Timeout``, ``--timeout``, an action waiting for the arm — waits on one :class:`Clock`.

:class:`SimClock` is simulated time, advanced by one loop in fixed steps; in each step every
simulated device steps in turn (:meth:`SimClock.every`), so the arm, the F/T sensor and the
camera see the same instant. With a ``rate`` it is paced to ``rate`` × wall time (a loaded CPU
slows it down, it never skips a step). With ``rate=None`` (``--rate max``) it runs in lockstep
with the tree: it advances only while every *participant* — the runner's thread and the
actions' worker threads — is waiting for a simulated instant, and then straight to the earliest
one. Work on those threads (planning) takes no simulated time, however long it takes: a run's
simulated timeline, and so its journal, does not depend on the machine's speed or load.

A device whose step raises is lost: it steps no more, the clock records why
(:attr:`SimClock.failures`) and tells :meth:`SimClock.on_failure`'s callbacks, which take it off
the bus; the others go on. An exception in the clock's own loop stops the clock (every waiter
returns) and is recorded as the device ``sim-clock``.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator

POLL_S = 0.05  # wall seconds: how often a waiter looks up from its wait (for signals)
EPSILON_S = 1e-9  # instants closer than this are one (steps are sums of floats)
STEP_S = 0.002  # a simulated cell's step: its F/T sensor's period (500 Hz); the arm steps every two
CLOCK_DEVICE = "sim-clock"  # the device a failure of the clock's own loop is recorded as
PHYSICS_DEVICE = "mujoco"  # the steps of a physics engine every driver reads (drivers/host.py)
WHOLE_CELL = (CLOCK_DEVICE, PHYSICS_DEVICE)  # a failure of one of these takes every driver with it


class Event:
    """A flag threads wait on, like :class:`threading.Event`, whose :meth:`set` the clock sees
    at once: a simulated clock never advances past the instant an event was set at."""

    def __init__(self, clock: Clock):
        self._clock = clock
        self._flag = False

    def set(self) -> None:
        with self._clock.condition:
            self._flag = True
            self._clock.condition.notify_all()

    def clear(self) -> None:
        with self._clock.condition:
            self._flag = False

    def is_set(self) -> bool:
        return self._flag

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until set or ``timeout_s`` of the clock's time passed; whether it is set."""
        end = math.inf if timeout_s is None else self._clock.now() + timeout_s
        self._clock.sleep_until(end, self)
        return self._flag


class Clock:
    """Wall time (``time.monotonic``): real devices, and drivers served apart."""

    mode = "wall"

    def __init__(self) -> None:
        self.condition = threading.Condition()

    def now(self) -> float:
        return time.monotonic()

    def event(self) -> Event:
        return Event(self)

    def sleep(self, seconds: float, event: Event | None = None) -> bool:
        """Wait ``seconds`` of this clock's time, or less if ``event`` is set; whether it is."""
        return self.sleep_until(self.now() + seconds, event)

    def sleep_until(self, when: float, event: Event | None = None, poll_s: float | None = None) -> bool:
        """Wait until this clock reads ``when`` or ``event`` is set; with ``poll_s``, return
        after at most that many wall seconds anyway. Whether the event is set."""
        with self.condition:
            self._wait(lambda: (event is not None and event.is_set()) or self.now() >= when, poll_s, when)
        return event is not None and event.is_set()

    def _wait(self, done: Callable[[], bool], poll_s: float | None, when: float = math.inf) -> bool:
        """Wait on the condition (held by the caller) until ``done()``, looking up every POLL_S
        and when this clock reads ``when`` (wall time: nobody notifies then); False when
        ``poll_s`` wall seconds passed first."""
        give_up = time.monotonic() + poll_s if poll_s is not None else math.inf
        while not done():
            left = give_up - time.monotonic()
            if left <= 0:
                return False
            self.condition.wait(min(left, POLL_S, max(when - self.now(), 0.0)))
        return True

    def join(self) -> None:
        """Count one more participant (see SimClock), busy until it waits; the thread that is
        it calls :meth:`adopt`. Nothing for wall time."""

    def adopt(self) -> None:
        """The calling thread is the participant counted by the last :meth:`join`."""

    def leave(self) -> None:
        """The calling thread's participation ends."""

    @contextlib.contextmanager
    def participating(self) -> Iterator[None]:
        """The calling thread participates while the block runs."""
        self.join()
        self.adopt()
        try:
            yield
        finally:
            self.leave()

    def quiesce(self, poll_s: float | None = None) -> bool:
        """Wait until the run's other threads are idle (see SimClock); with ``poll_s``, return
        after at most that many wall seconds anyway. Whether they are. At once for wall time."""
        return True

    def close(self) -> None:
        """Stop any thread the clock runs; waiters return."""


class SimClock(Clock):
    """Simulated time in steps of ``step_s``; paced at ``rate`` × wall time, or with
    ``rate=None`` in lockstep with its participants (see the module)."""

    def __init__(self, step_s: float, rate: float | None = None):
        super().__init__()
        if not (step_s > 0 and (rate is None or rate > 0)):
            raise ValueError(f"a simulated clock needs a positive step and rate, got {step_s}, {rate}")
        self.step_s, self.rate = step_s, rate
        self.mode = "max" if rate is None else f"x{rate:g}"
        self.steps = 0
        self._now = 0.0
        self._busy = 0  # participants not waiting for a simulated instant
        self._local = threading.local()  # .participant: whether the thread is one
        self._waits: dict[int, tuple[float, Event | None]] = {}  # what each waiting thread waits for
        self._devices: list[tuple[int, Callable[[float], None], str]] = []  # every how many steps, the step, whose
        self._settle: list[Callable[[], None]] = []
        self.failures: list[tuple[str, str]] = []  # (device, what its step raised), in the order they failed
        self._failure_callbacks: list[Callable[[str, str], None]] = []
        self._reported = 0  # failures told to the callbacks
        self._running = True
        self._thread = threading.Thread(target=self._run, name="sim-clock", daemon=True)
        self._thread.start()

    def now(self) -> float:
        return self._now

    def every(self, period_s: float, step: Callable[[float], None], device: str = "") -> None:
        """Call ``step(dt)`` every ``period_s`` of simulated time (a whole number of steps), in
        the order the devices were added, on the clock's thread; ``device`` names it when its
        step raises."""
        steps = round(period_s / self.step_s)
        if steps < 1 or not math.isclose(steps * self.step_s, period_s, rel_tol=1e-6):
            raise ValueError(f"a period of {period_s} s is not a whole number of {self.step_s} s steps")
        with self.condition:
            self._devices.append((steps, step, device or getattr(step, "__qualname__", "device")))

    def on_failure(self, callback: Callable[[str, str], None]) -> None:
        """Call ``callback(device, error)`` (on the clock's thread, outside its lock) when a
        device's step raises, or the clock's loop (device ``sim-clock``); at once for those that
        already did (a device can fail before the one who listens has started)."""
        with self.condition:
            self._failure_callbacks.append(callback)
            told = self.failures[: self._reported]
        for device, error in told:
            callback(device, error)

    def settle(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` before waiters wake (lockstep), after the steps that led there, in the
        order added: the drivers send their latest states, the run waits until they arrived."""
        self._settle.append(hook)

    def join(self) -> None:
        with self.condition:
            self._busy += 1

    def adopt(self) -> None:
        self._local.participant = True

    def leave(self) -> None:
        self._local.participant = False
        with self.condition:
            self._busy -= 1
            self.condition.notify_all()

    def sleep_until(self, when: float, event: Event | None = None, poll_s: float | None = None) -> bool:
        me = threading.get_ident()
        with self.condition:
            participant = self.rate is None and getattr(self._local, "participant", False)
            if participant:  # waiting now, for this instant or this event
                self._busy -= 1
                self._waits[me] = (when, event)
                self.condition.notify_all()
            try:
                self._wait(
                    lambda: not self._running or (event is not None and event.is_set()) or self._now >= when, poll_s
                )
            finally:
                if participant:
                    del self._waits[me]
                    self._busy += 1
        return event is not None and event.is_set()

    def quiesce(self, poll_s: float | None = None) -> bool:
        """Lockstep: wait until every other participant waits for a later instant or for an event
        not set, or has left. The runner does before it ticks, so that what work woken at the same
        instant does (finish, or wait again) has happened, whatever the threads' speeds."""
        if self.rate is not None or not getattr(self._local, "participant", False):
            return True
        with self.condition:
            return self._wait(lambda: not self._running or self._quiet(), poll_s)

    def _quiet(self) -> bool:
        """Whether the calling participant is the only one busy and no waiter is due (caller holds
        the condition)."""
        return self._busy == 1 and all(
            self._now < when and not (event is not None and event.is_set()) for when, event in self._waits.values()
        )

    def close(self) -> None:
        with self.condition:
            self._running = False
            self.condition.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(5.0)

    def _target(self) -> float | None:
        """Lockstep: the instant to advance to, or None while a participant works or an event
        it waits for is set (caller holds the condition)."""
        if self._busy > 0 or any(event is not None and event.is_set() for _, event in self._waits.values()):
            return None
        target = min((when for when, _ in self._waits.values()), default=math.inf)
        return target if math.isfinite(target) else None

    def _step(self) -> None:
        """One step of every device, to the step's instant (which the clock reads meanwhile, so
        what a device publishes in its step carries it)."""
        self.steps += 1
        self._now = self.steps * self.step_s
        for entry in list(self._devices):
            every, step, device = entry
            if self.steps % every == 0:
                try:
                    step(every * self.step_s)
                except Exception as exc:  # noqa: BLE001 - a device that raised is lost, the others go on
                    self._devices.remove(entry)
                    self.failures.append((device, f"{type(exc).__name__}: {exc}"))

    def _report_failures(self) -> None:
        """Tell the callbacks of the failures not told yet (caller does not hold the condition)."""
        with self.condition:
            new, self._reported = self.failures[self._reported :], len(self.failures)
            callbacks = list(self._failure_callbacks)
        for device, error in new:
            for callback in callbacks:
                callback(device, error)

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - the clock's own failure: nothing steps, every waiter returns
            with self.condition:
                self._running = False
                self.failures.append((CLOCK_DEVICE, f"{type(exc).__name__}: {exc}"))
                self.condition.notify_all()
        self._report_failures()

    def _loop(self) -> None:
        started, paced_steps = time.monotonic(), 0
        while True:
            with self.condition:
                if not self._running:
                    return
                if self.rate is None:
                    target = self._target()
                    if target is None or target <= self._now:  # nothing to advance to (yet)
                        self.condition.wait(POLL_S)
                        continue
                    stepped = self._now < target - EPSILON_S
                    while self._now < target - EPSILON_S:  # every step, none skipped, up to the instant
                        self._step()
                    self._now = max(self._now, target)  # a step's instant, or the one asked for within EPSILON_S
                    if stepped:
                        for hook in self._settle:
                            hook()
                else:
                    self._step()
                    paced_steps += 1
                self.condition.notify_all()
                failed = len(self.failures) > self._reported
            if failed:
                self._report_failures()
            if self.rate is not None:
                ahead = started + paced_steps * self.step_s / self.rate - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
