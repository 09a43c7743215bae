"""The simulated gripper: a Hand-E that opens, and closes on what is between its fingers.

Bus interface (device ``gripper``; docs/bus.md):

- ``open`` ``{}`` → ``{"width": m}``: fully open; a held object is let go where it is.
- ``close`` ``{}`` → ``{"width": m, "holding": name or null}``: the fingers stop on the pen between
  them (held from now on at its *true* in-hand pose) or close fully on nothing.
- state at 50 Hz: ``{"width": m, "holding": name or null, "true_in_hand": {"xyz": [m], "rpy": [deg]}}``;
  ``true_in_hand`` is the simulation's truth, for tests and result figures: a real Hand-E reports
  no such thing, so trees estimate the in-hand pose from the camera.

On MuJoCo (the host's ``engine``) open and close drive the fingers' actuators and reply at once
with what the fingers will show: closing, the pen between them and its width (as the native
gripper closes on it); the state then says what MuJoCo has: ``holding`` the body both pads touch,
``width`` the pads' distance while they move, the reply's once they stopped (the Hand-E's motion
is done: at its target, on what it holds, or against what blocks it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.bus import DriverEndpoint
from shokunin.drivers.arm import SimArm
from shokunin.drivers.world import TrueWorld
from shokunin.runtime.clock import SimClock

pin = lazy.load("pinocchio")

STILL = 1e-4  # m: on MuJoCo the fingers have stopped when they move less than this in a state's period


class SimGripper:
    def __init__(
        self,
        session,
        arm: SimArm,
        world: TrueWorld,
        clock: SimClock,
        state_hz: float = 50.0,
        cell: str = "sim",
        faults=None,
        lockstep: bool = False,
        engine=None,
    ):
        self.arm, self.world = arm, world
        self.engine = engine  # a MujocoCell whose fingers this drives, or None: they close kinematically
        self.gripper = arm.robot.gripper
        self.width = self.gripper.max_opening if engine is None else engine.finger_width()  # as commanded
        self.period = 1.0 / state_hz
        self._commanded_at = 0.0  # s: when the last open or close came (simulated)
        self._last = self.width  # m: the pads' distance at the last state (MuJoCo)
        self.endpoint = DriverEndpoint(
            session,
            "gripper",
            {"open": self._open, "close": self._close},
            cell=cell,
            faults=faults,
            lockstep=lockstep,
            clock=clock,
        )
        clock.every(1.0 / state_hz, self._tick, "gripper")

    def _tcp(self) -> pin.SE3:
        return self.arm.robot.fk(self.arm.configuration())

    def _open(self, request: dict[str, Any]) -> dict[str, Any]:
        if self.engine is None:
            self.world.release(self._tcp())
        else:
            with self.engine.lock:
                self.engine.set_grip(False)
        self.width, self._commanded_at = self.gripper.max_opening, self.arm.sim_time
        return {"width": self.width}

    def _close(self, request: dict[str, Any]) -> dict[str, Any]:
        if self.world.held is not None:  # already closed on it
            return {"width": self.width, "holding": self.world.held}
        if self.engine is None:
            grasped = self.world.grasp(self._tcp(), self.width, self.gripper.pad_depth)
        else:
            grasped = self.world.between(self._tcp(), self.width, self.gripper.pad_depth)
            with self.engine.lock:
                self.engine.set_grip(True)
        self.width, self._commanded_at = (grasped[1] if grasped else 0.0), self.arm.sim_time
        return {"width": self.width, "holding": grasped[0] if grasped else None}

    def _width(self) -> float:
        """The width the fingers report, at each state: as commanded; on MuJoCo the pads'
        distance while they move, the command's once they stopped (a period after it at least)."""
        if self.engine is None:
            return self.width
        with self.engine.lock:
            width = self.engine.finger_width()
        still = abs(width - self._last) < STILL and self.arm.sim_time - self._commanded_at > self.period
        self._last = width
        return self.width if still else width

    def state(self) -> dict[str, Any]:
        width = self._width()
        with self.world.lock:
            held, in_hand = self.world.held, self.world.in_hand
        message: dict[str, Any] = {"width": width, "holding": held, "true_in_hand": None}
        if in_hand is not None:
            rpy = np.degrees(pin.rpy.matrixToRpy(in_hand.rotation))
            message["true_in_hand"] = {"xyz": in_hand.translation.tolist(), "rpy": rpy.tolist()}
        return message

    def _tick(self, dt: float) -> None:
        self.endpoint.publish("state", self.state())

    def close(self) -> None:
        self.endpoint.close()
