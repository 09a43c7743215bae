"""The simulated arm: executes time-parameterised joint trajectories in simulated real time.

Bus interface (device ``arm``; docs/bus.md):

- ``move`` ``{"times": [s...], "positions": [[rad...]...]}`` → ``{"trajectory": id, "duration_s": T}``.
  The first point must be the arm's current configuration (within 1 mrad); every point within
  the joint limits and every step within the velocity limits, else an error reply and nothing
  moves. A new move replaces the one running.
- ``stop`` ``{}`` → ``{"q": [...]}``: the arm holds where it is.
- state, at ``state_hz`` of simulated time: ``{"t": s, "q": [...], "moving": bool,
  "trajectory": id running or last run, "done": id of the last trajectory finished}``.

Simulated time runs at ``rate`` × real time (1 by default, so a tree sees hardware timing).
Faults (``shokunin.faults``): ``reject`` refuses the next move, ``stall`` freezes the motion for
``duration_s`` while the arm still reports moving, ``crash`` ends the driver (its liveliness goes).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from ..bus import CommandError, DriverEndpoint
from ..faults import Fault, FaultPlan
from ..skills.robot import Robot

START_TOLERANCE = 1e-3  # rad: how far a trajectory's first point may be from where the arm is


class SimArm:
    """The arm's simulated backend and its bus endpoint; runs its own control thread."""

    def __init__(
        self, session, robot: Robot, q0: np.ndarray, state_hz: float = 250.0, rate: float = 1.0, cell: str = "sim",
        faults: FaultPlan | None = None,
    ):
        self.robot = robot
        self.faults = faults if faults is not None else FaultPlan()
        if rate <= 0:
            raise ValueError(f"the simulation rate must be positive, got {rate}")
        self.moves = 0  # move commands served, for count-triggered faults
        self.stall: Fault | None = None
        self._reject_next = False
        self.q = np.array(q0, dtype=float)
        self.state_hz, self.rate = state_hz, rate
        self.sim_time = 0.0
        self._lock = threading.Lock()
        self._trajectory: tuple[int, float, np.ndarray, np.ndarray] | None = None  # id, start time, times, positions
        self._last_id = 0
        self._done = 0
        self._running = True
        self.endpoint = DriverEndpoint(session, "arm", {"move": self._move, "stop": self._stop}, cell=cell, faults=self.faults)
        self._thread = threading.Thread(target=self._loop, name="sim-arm", daemon=True)
        self._thread.start()

    def _fire(self) -> None:
        """Apply the arm faults due now (caller holds the lock); each is published, and so
        journaled, as it fires. A reject refuses the next move, whenever it fired."""
        for fault in self.faults.fire("arm", self.sim_time, self.moves):
            self.endpoint.publish("fault", {"driver": "arm", **fault.event()})
            if fault.kind == "reject":
                self._reject_next = True
            elif fault.kind == "stall":
                self.stall = fault
            elif fault.kind == "crash":
                self._running = False  # the control loop ends and the driver leaves the bus

    def _move(self, request: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            self.moves += 1
            self._fire()
            if not self._running:
                raise CommandError("refused: the arm crashed (injected fault 'crash')")
            if self._reject_next:
                self._reject_next = False
                raise CommandError("refused: protective stop (injected fault 'reject')")
        try:
            times = np.asarray(request["times"], dtype=float)
            positions = np.asarray(request["positions"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise CommandError(f"move needs 'times' (s) and 'positions' (rad, one row per time): {exc}") from None
        if positions.ndim != 2 or positions.shape != (len(times), self.robot.nq) or len(times) < 2:
            raise CommandError(f"expected at least 2 times and as many rows of {self.robot.nq} joint positions")
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise CommandError("times must start at 0 and increase")
        outside = np.flatnonzero(np.any((positions < self.robot.lower) | (positions > self.robot.upper), axis=1))
        if len(outside):
            row = positions[outside[0]]
            joint = int(np.argmax(np.maximum(self.robot.lower - row, row - self.robot.upper)))
            raise CommandError(
                f"point {outside[0]} puts joint {joint} at {row[joint]:.3f} rad, outside "
                f"[{self.robot.lower[joint]:.3f}, {self.robot.upper[joint]:.3f}]; nothing moved"
            )
        speeds = np.abs(np.diff(positions, axis=0)) / np.diff(times)[:, None]
        too_fast = np.flatnonzero(np.any(speeds > self.robot.velocity_limit * 1.001, axis=1))
        if len(too_fast):
            joint = int(np.argmax(speeds[too_fast[0]] / self.robot.velocity_limit))
            raise CommandError(
                f"step {too_fast[0]} moves joint {joint} at {speeds[too_fast[0], joint]:.2f} rad/s, "
                f"over its limit of {self.robot.velocity_limit[joint]:.2f}; nothing moved"
            )
        with self._lock:
            if np.max(np.abs(positions[0] - self.q)) > START_TOLERANCE:
                raise CommandError(f"the trajectory starts {np.max(np.abs(positions[0] - self.q)):.4f} rad away from the arm")
            self._last_id += 1
            self._trajectory = (self._last_id, self.sim_time, times, positions)
            return {"trajectory": self._last_id, "duration_s": float(times[-1])}

    def _stop(self, request: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            self._trajectory = None
            return {"q": self.q.tolist()}

    def _step(self, dt: float) -> dict[str, Any]:
        with self._lock:
            self.sim_time += dt
            self._fire()
            if self.stall is not None and self.stall.active(self.sim_time) and self._trajectory is not None:
                number, start, times, positions = self._trajectory
                self._trajectory = (number, start + dt, times, positions)  # the motion makes no progress
            elif self._trajectory is not None:
                number, start, times, positions = self._trajectory
                elapsed = self.sim_time - start
                if elapsed >= times[-1]:
                    self.q = positions[-1].copy()
                    self._trajectory, self._done = None, number
                else:
                    k = int(np.searchsorted(times, elapsed, side="right")) - 1
                    share = (elapsed - times[k]) / (times[k + 1] - times[k])
                    self.q = positions[k] + share * (positions[k + 1] - positions[k])
            return {
                "t": round(self.sim_time, 6),
                "q": self.q.tolist(),
                "moving": self._trajectory is not None,
                "trajectory": self._trajectory[0] if self._trajectory else self._last_id,
                "done": self._done,
            }

    def _loop(self) -> None:
        period = 1.0 / self.state_hz
        next_wake = time.monotonic()
        while self._running:
            state = self._step(period)
            if not self._running:
                break
            self.endpoint.publish("state", state)
            next_wake += period / self.rate
            time.sleep(max(0.0, next_wake - time.monotonic()))
        self.endpoint.close()  # crashed or closed: the liveliness token goes

    def close(self) -> None:
        self._running = False
        if threading.current_thread() is not self._thread:
            self._thread.join(1.0)
        self.endpoint.close()
