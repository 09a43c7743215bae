"""Arm motion actions: thin layers that time a motion (skills) and have the arm driver run it."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from ..async_action import AsyncAction
from ..ports import In
from ..registry import register
from ..skills.timing import Limits, time_parameterize

ACCELERATION = 3.0  # rad/s², per joint, at speed 1 (URDFs carry no acceleration limits)
JERK = 30.0  # rad/s³
SAMPLE_S = 0.008  # spacing of the trajectory points sent to the driver
LATE_S = 2.0  # simulated seconds past its plan after which a motion counts as failed (a stalled arm)


@register
class MoveJoints(AsyncAction):
    """Move the arm to the joint configuration ``goal`` on a straight joint-space path, timed
    by Ruckig at ``speed`` × the joint velocity limits. Halting stops the arm; losing the arm
    driver fails the action at once."""

    PORTS = (
        In("goal", list, doc="joint positions, rad"),
        In("speed", float, 0.5, "share of the joint velocity limits, (0, 1]"),
        In("arm", str, "ur3", "the arm model whose limits apply"),
    )

    def setup(self, **kwargs: Any) -> None:
        self.bus = self.context.bus  # connects, or starts the embedded drivers, before the first tick
        self.robot = self.context.robot(self.get("arm"))

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> bool:
        if not 0 < inputs["speed"] <= 1:
            raise ValueError(f"speed must be in (0, 1], got {inputs['speed']}")
        if not self.bus.wait_alive("arm", 2.0):
            raise RuntimeError("the arm driver is not on the bus")
        latest = self._wait_state(cancel)
        goal = np.asarray(inputs["goal"], dtype=float)
        if goal.shape != (self.robot.nq,):
            raise ValueError(f"goal needs {self.robot.nq} joint positions, got {len(goal)}")
        limits = Limits(self.robot.velocity_limit * inputs["speed"], np.full(self.robot.nq, ACCELERATION * inputs["speed"]),
                        np.full(self.robot.nq, JERK * inputs["speed"]))  # fmt: skip
        trajectory = time_parameterize(np.array([latest["q"], goal]), limits, dt=SAMPLE_S)
        reply = self.bus.request("arm", "move", {"times": trajectory.times.tolist(), "positions": trajectory.positions.tolist()})
        deadline = self.bus.state("arm").message["t"] + trajectory.duration + LATE_S  # simulated time, as the driver runs
        while not cancel.wait(0.005):
            if not self.bus.alive("arm"):
                raise RuntimeError("the arm driver was lost during the motion")
            state = self.bus.state("arm").message
            if state["done"] >= reply["trajectory"]:
                return True
            if state["t"] > deadline:
                self.bus.request("arm", "stop")
                raise RuntimeError("the arm did not finish its trajectory in time")
        if self.bus.alive("arm"):
            self.bus.request("arm", "stop")  # halted: the arm holds where it is
        return False

    def _wait_state(self, cancel: threading.Event) -> dict[str, Any]:
        end = time.monotonic() + 2.0
        while (latest := self.bus.state("arm")) is None:
            if time.monotonic() > end or cancel.is_set():
                raise RuntimeError("no state from the arm driver")
            time.sleep(0.005)
        return latest.message
