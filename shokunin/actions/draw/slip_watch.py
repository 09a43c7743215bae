"""The slip monitor: judges the F/T readings while a stroke is drawn (thesis §3.5.2's lost
surface, in-hand slip and blocked surface)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.skills.draw import drawing

pin = lazy.load("pinocchio")


class SlipWatch:
    """Watches the F/T state during force mode, averaged over the last ``WINDOW`` readings (the
    sensor's noise would otherwise look like slippage): once the tool is past the descent to the
    first point and the contact force has been reached, a slippage on two readings running stops
    the stroke, named by the first of them (a block's push across the pen shows before its lever
    about the fingers). A reading's slippage is what :func:`drawing.slippage` sees; where it sees
    none, a moment at the pen's tip (:func:`drawing.turned_in_hand`, over the last
    ``TIP_WINDOW``: the force's noise has a lever there) is an ``in_hand_slip``. It keeps each
    reading's force along the pen and across it (:attr:`profile`: the thesis's Fig. 3.21)."""

    WINDOW = 10
    TIP_WINDOW = 50  # 0.2 s of the arm's 250 Hz state

    def __init__(self, bus, in_hand: pin.SE3, force: float, tcp_in_flange: np.ndarray):
        self.bus, self.in_hand, self.commanded, self.tcp_in_flange = bus, in_hand, force, tcp_in_flange
        self.touched, self.suspect = False, 0
        self.onset: str | None = None  # the kind of the first of the suspect readings running
        self.kind: str | None = None
        self.point, self.force = -1, np.zeros(3)
        self.readings: list[np.ndarray] = []
        self.profile: dict[str, list[float]] = {"sensor_t": [], "along_n": [], "across_n": []}

    def __call__(self, arm_state: dict[str, Any]) -> bool:
        latest = self.bus.state("ft")
        if latest is None:
            return False
        self.readings = [
            *self.readings[-self.TIP_WINDOW + 1 :],
            np.concatenate([latest.message["force"], latest.message["torque"]]),
        ]
        self._keep(latest.message)
        mean = np.mean(self.readings[-self.WINDOW :], axis=0)
        force, torque = mean[:3], mean[3:]
        along = float(force @ self.in_hand.rotation[:, 2])
        if not self.touched:  # judged only on the stroke itself, pressed as commanded (not on the way down)
            self.touched = (
                arm_state.get("path_point", -1) >= 1
                and len(self.readings) >= self.WINDOW
                and along > 0.8 * self.commanded
            )
            return False
        kind = drawing.slippage(force, torque, self.in_hand, self.commanded, self.tcp_in_flange)
        if (
            kind is None
            and len(self.readings) == self.TIP_WINDOW
            and drawing.turned_in_hand(np.array(self.readings), self.in_hand, self.tcp_in_flange)
        ):
            kind = "in_hand_slip"
        if kind is None:
            self.suspect, self.onset = 0, None
            return False
        self.suspect, self.onset = self.suspect + 1, self.onset or kind
        if self.suspect >= 2:
            self.kind, self.point, self.force = self.onset, int(arm_state.get("path_point", -1)), force
            return True
        return False

    def _keep(self, reading: dict[str, Any]) -> None:
        """A new reading's force along the pen and across it in the profile."""
        t = reading.get("t")
        if t is None or (self.profile["sensor_t"] and t <= self.profile["sensor_t"][-1]):
            return  # no time, or a reading kept already
        force = np.asarray(reading["force"], dtype=float)
        axis = self.in_hand.rotation[:, 2]
        along = float(force @ axis)
        self.profile["sensor_t"].append(round(float(t), 4))
        self.profile["along_n"].append(round(along, 3))
        self.profile["across_n"].append(round(float(np.linalg.norm(force - along * axis)), 3))
