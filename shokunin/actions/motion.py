"""Arm motion actions: thin layers that time a motion (skills) and have the arm driver run it."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin.bus import BusError
from shokunin.cell import cell_of
from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.clock import Event
from shokunin.runtime.errors import DeviceFault
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register
from shokunin.skills.motion.timing import Limits, time_parameterize

ACCELERATION = 3.0  # rad/s², per joint, at speed 1 (URDFs carry no acceleration limits)
JERK = 30.0  # rad/s³
SAMPLE_S = 0.008  # spacing of the trajectory points sent to the driver
WATCH_POLL_S = 0.004  # s: a watched motion (force mode) reads every arm state (250 Hz)
POLL_S = 0.02  # s: an unwatched one looks for its end at the tick rate (a halt is seen at once)
LATE_S = 2.0  # simulated seconds past its plan after which a motion counts as failed (a stalled arm)
PATH_TOLERANCE = 0.002  # rad: dense paths are thinned to this, so the arm stops only where they turn
STATE_STALE_S = 2.0  # s: an arm state older than this means its driver stopped publishing (it publishes at 250 Hz)


@register
class MoveJoints(AsyncAction):
    """Move the arm to the joint configuration ``goal`` on a straight joint-space path, timed
    by Ruckig at ``speed`` × the joint velocity limits. Halting stops the arm; losing the arm
    driver fails the action at once."""

    PORTS = (
        In("goal", list, doc="joint positions, rad"),
        In("speed", float, 0.5, "share of the joint velocity limits, (0, 1]"),
        In("arm", str, "", 'the arm model whose limits apply (ur3, xarm7, panda; "": the scene\'s)'),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        problems = []
        goal, speed = ports.get("goal"), ports.get("speed")
        if goal is not None and goal.key is None and not _finite_numbers(goal.literal):
            problems.append(f"goal must be finite joint positions (rad), got {goal.literal!r}")
        if speed is not None and speed.key is None and not 0 < speed.literal <= 1:  # false for NaN too
            problems.append(f"speed must be in (0, 1], got {speed.literal}")
        return problems

    def setup(self, **kwargs: Any) -> None:
        cell = cell_of(self)
        self.bus = cell.bus  # connects, or starts the embedded drivers, before the first tick
        self.robot = cell.robot(self.get("arm") or cell.scene.arm)

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        if not 0 < inputs["speed"] <= 1:
            raise ValueError(f"speed must be in (0, 1], got {inputs['speed']}")
        if not _finite_numbers(inputs["goal"]) or len(inputs["goal"]) != self.robot.nq:
            raise ValueError(f"goal must be {self.robot.nq} finite joint positions (rad), got {inputs['goal']!r}")
        goal = np.asarray(inputs["goal"], dtype=float)
        if not self.robot.within_limits(goal):
            raise ValueError(f"goal {goal.round(3).tolist()} is outside the joint limits")
        return run_path(self.bus, self.robot, goal[None], cancel, inputs["speed"])


def _finite_numbers(values: Any) -> bool:
    return isinstance(values, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in values
    )


def arm_state(bus, cancel: Event) -> dict[str, Any]:
    """The arm's latest state, waiting up to 2 s for the first; DeviceFault when it is older than
    STATE_STALE_S (the driver stopped publishing). Both on the run's clock."""
    clock = bus.clock
    end = clock.now() + 2.0
    while (latest := bus.state("arm")) is None:
        if clock.now() > end or cancel.is_set():
            raise DeviceFault("arm", "no state from the arm driver")
        cancel.wait(0.005)
    if clock.now() - latest.received > STATE_STALE_S:
        raise DeviceFault("arm", f"no state for {clock.now() - latest.received:.1f} s")
    return latest.message


def run_path(bus, robot, path: np.ndarray, cancel: Event, speed: float) -> bool:
    """Time a joint path from where the arm is through every waypoint (Ruckig, at ``speed`` ×
    the joint limits; dense paths thinned to PATH_TOLERANCE) and have the arm run it. False
    when cancelled (the arm stops); RuntimeError when the arm is lost or stalls."""
    if not np.isfinite(path).all():
        raise ValueError("the path holds a non-finite joint position")
    if not bus.wait_alive("arm", 2.0):
        raise DeviceFault("arm", "the arm driver is not on the bus")
    q = np.asarray(arm_state(bus, cancel)["q"])
    waypoints = np.vstack([q, path])
    moving = np.max(np.abs(waypoints[1:] - waypoints[:-1]), axis=1) > 1e-6
    if not moving.any():
        return True
    limits = Limits(
        robot.velocity_limit * speed, np.full(robot.nq, ACCELERATION * speed), np.full(robot.nq, JERK * speed)
    )
    trajectory = time_parameterize(waypoints, limits, dt=SAMPLE_S, tolerance=PATH_TOLERANCE)
    try:
        reply = bus.request(
            "arm", "move", {"times": trajectory.times.tolist(), "positions": trajectory.positions.tolist()}
        )
    except BusError:  # refused, or its reply lost: whether it moves is not known, so it stops
        halt(bus)
        raise
    return wait_done(bus, reply["trajectory"], trajectory.duration, cancel)


def wait_done(bus, trajectory: int, duration: float, cancel: Event, watch=None) -> bool:
    """Wait for the arm to finish ``trajectory`` (``duration`` s of simulated time, LATE_S of
    grace). False when cancelled or when ``watch(state)`` says stop (the arm stops either
    way); DeviceFault when the arm is lost or its state stops; RuntimeError when it stalls or
    reports why its force mode stopped."""
    deadline = bus.state("arm").message["t"] + duration + LATE_S
    try:
        while not cancel.wait(POLL_S if watch is None else WATCH_POLL_S):
            if not bus.alive("arm"):
                raise DeviceFault("arm", "the arm driver was lost during the motion")
            state = arm_state(bus, cancel)
            if state["done"] >= trajectory:
                return True
            if state["trajectory"] == trajectory and state.get("error"):
                raise RuntimeError(state["error"])
            if watch is not None and watch(state):
                break
            if state["t"] > deadline:
                raise RuntimeError("the arm did not finish its trajectory in time")
    except Exception:
        if bus.alive("arm"):  # whatever went wrong here, the arm does not go on alone
            halt(bus)
        raise
    if bus.alive("arm"):
        halt(bus)
    return False


def halt(bus, wait_s: float = 1.0) -> None:
    """Stop the arm and wait until its state shows it held (a move planned from a state read
    before the stop would start where the arm no longer is)."""
    held = np.asarray(bus.request("arm", "stop")["q"])
    end = bus.clock.now() + wait_s
    while bus.clock.now() < end:
        state = bus.state("arm").message
        if not state["moving"] and np.allclose(state["q"], held, atol=1e-9):
            return
        bus.clock.sleep(0.002)
