"""The bending machine's leaves: home it, bend, release the wire. Each sends one command to the
``bender`` driver and waits, on the run's clock, for the state to say the motion is done or why
it failed; a halt quick-stops the roller; a lost driver ends the run (exit 3)."""

from __future__ import annotations

import math
from typing import Any

from shokunin.bus import BusError
from shokunin.cell import cell_of
from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.clock import Event
from shokunin.runtime.errors import DeviceFault
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register

POLL_S = 0.005  # s: how often a leaf looks at the bender's state: the drive's TPDO inhibit time, no faster
STATE_STALE_S = 1.0  # s: a state older than this means the driver stopped publishing
ANGLE_LIMIT_DEG = 150.0  # shokunin.drivers.bender.ANGLE_LIMIT_DEG
MIN_SPEED_DEG_S, MAX_SPEED_DEG_S = 1.0, 90.0  # shokunin.drivers.bender's
HOME_S = 20.0  # s of simulated time a homing may take (400° at the search speed, and back)
LATE_S = 2.0  # s past a bend's own time after which it counts as stalled


class BenderAction(AsyncAction):
    """A leaf that runs one motion of the bending machine."""

    def setup(self, **kwargs: Any) -> None:
        self.bus = cell_of(self).bus  # starts the embedded drivers, or connects, before the first tick

    def state(self, cancel: Event) -> dict[str, Any]:
        """The bender's latest state, waiting up to STATE_STALE_S for the first; DeviceFault when
        there is none or it is older (the driver stopped publishing)."""
        clock = self.bus.clock
        end = clock.now() + STATE_STALE_S
        while (latest := self.bus.state("bender")) is None and clock.now() < end and not cancel.is_set():
            cancel.wait(POLL_S)
        if latest is None or clock.now() - latest.received > STATE_STALE_S:
            raise DeviceFault("bender", "no state from the bender driver")
        return latest.message

    def run(self, command: str, request: dict[str, Any], within_s: float, cancel: Event) -> dict[str, Any] | None:
        """Send ``command`` and wait for its motion (``within_s`` s of simulated time at most):
        the command's reply when done, None when halted (the roller quick-stops); RuntimeError
        naming why it failed; DeviceFault when the driver goes."""
        if not self.bus.wait_alive("bender", 2.0):
            raise DeviceFault("bender", "the bender driver is not on the bus")
        reply = self.bus.request("bender", command, request, timeout_s=5.0)
        motion, deadline = reply["motion"], self.bus.clock.now() + within_s
        while not cancel.wait(POLL_S):
            if not self.bus.alive("bender"):
                raise DeviceFault("bender", f"the bender driver was lost during {command}")
            state = self.state(cancel)
            if state["failed"] == motion:
                raise RuntimeError(f"bender {command}: {state['error']}")
            if state["done"] == motion:
                return reply
            if max(state["done"], state["failed"]) > motion:  # a later motion ended: this one's end was not seen
                raise RuntimeError(f"bender {command}: replaced before its end was seen")
            if self.bus.clock.now() > deadline:
                self.quick_stop()
                why = "" if state["answering"] else "; the drive does not answer on CAN"
                raise RuntimeError(f"bender {command}: not done in {within_s:.1f} s (at {state['angle_deg']}°{why})")
        self.quick_stop()
        return None

    def quick_stop(self) -> None:
        try:
            self.bus.request("bender", "stop")
        except BusError:
            pass  # lost: its liveliness says so


@register
class HomeBender(BenderAction):
    """Home the bending machine on its photo-interrupter: the roller's angle counts from the
    machine's zero from then on."""

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        return self.run("home", {}, HOME_S, cancel) is not None


@register
class Bend(BenderAction):
    """Turn the bending roller to ``angle_deg`` from the machine's zero at ``speed_deg_s``. FAILURE
    naming why when the roller stalls (the driver resets the drive and homes it again) or the
    bend is refused. The machine bends in 2° steps: ``reached_deg`` says where it went, and
    ``torque_permille`` how hard the drive pushed on the way (the bender's state for the motion
    just done: the next motion has not begun)."""

    PORTS = (
        In("angle_deg", float, doc="the roller's angle to reach, degrees from the machine's zero"),
        In("speed_deg_s", float, 30.0, "the roller's speed, degrees a second"),
        Out("reached_deg", float, "the angle the roller went to: angle_deg to the machine's 2° step"),
        Out("torque_permille", int, "the drive's most torque during the bend, ‰ of its rated: the wire's load"),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "angle_deg", -ANGLE_LIMIT_DEG, ANGLE_LIMIT_DEG) + cls.check_range(
            ports, "speed_deg_s", MIN_SPEED_DEG_S, MAX_SPEED_DEG_S
        )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        angle, speed = inputs["angle_deg"], inputs["speed_deg_s"]
        if not (math.isfinite(angle) and math.isfinite(speed)):
            raise ValueError(f"bend angle and speed must be finite, got {angle}°, {speed}°/s")
        travel = abs(angle - self.state(cancel)["angle_deg"])
        reply = self.run("bend", {"angle_deg": angle, "speed_deg_s": speed}, travel / speed + LATE_S, cancel)
        if reply is None:
            return False
        return {"reached_deg": float(reply["angle_deg"]), "torque_permille": self.state(cancel)["peak_torque_permille"]}


@register
class ReleaseBender(BenderAction):
    """Turn the roller back to where the last bend began, off the wire (which springs back)."""

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        return self.run("retract", {}, 2 * ANGLE_LIMIT_DEG / 30.0 + LATE_S, cancel) is not None
