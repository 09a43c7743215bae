"""The simulated wrist force/torque sensor: the wrench of a held pen's tip on the true surface.

Bus interface (device ``ft``; docs/bus.md): state at ``state_hz`` (500) of simulated time,
``{"t": s, "force": [N], "torque": [N·m], "frame": "flange", "contact": bool}``: force and
torque on the sensor, in the flange frame, about its origin. The contact model
(``skills/contact.py``) pushes the tip of the pen held (at its true in-hand pose) against the
scene's true surface: stiffness × penetration along the normal, Coulomb friction against sliding.
Noise: Gaussian, 0.35 N and 0.007 N·m (the UR e-series' ±1 N / ±0.02 N·m precision at 3σ).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin

from ..bus import DriverEndpoint
from ..skills.contact import contact_force, signed_distance
from .arm import SimArm
from .world import TrueWorld

STIFFNESS = 5000.0  # N/m: a pen tip with its spring, against a rigid surface
FRICTION = 0.3
FORCE_NOISE, TORQUE_NOISE = 0.35, 0.007


class SimFT:
    def __init__(self, session, arm: SimArm, world: TrueWorld, state_hz: float = 500.0, rate: float = 1.0,
                 cell: str = "sim", seed: int = 0):  # fmt: skip
        self.arm, self.world = arm, world
        self.robot = arm.robot
        self.surface = world.scene.surface
        self.state_hz, self.rate = state_hz, rate
        self.rng = np.random.default_rng(seed)
        self.sim_time = 0.0
        self._previous_q: np.ndarray | None = None
        self._running = True
        self.endpoint = DriverEndpoint(session, "ft", {}, cell=cell)
        self._thread = threading.Thread(target=self._loop, name="sim-ft", daemon=True)
        self._thread.start()

    def _tip(self, q: np.ndarray, in_hand: pin.SE3) -> np.ndarray:
        return (self.robot.fk(q, "tcp") * in_hand).translation  # a pen's frame has its origin at the tip

    def wrench(self, q: np.ndarray, dt: float, previous_q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
        """Noise-free force and torque in the flange frame at configuration ``q``; the tip's
        sliding velocity comes from ``previous_q``, ``dt`` s before (none: at rest)."""
        with self.world.lock:
            held, in_hand = self.world.held, self.world.in_hand
        if held is None or self.surface is None:
            return np.zeros(3), np.zeros(3), False
        tip = self._tip(q, in_hand)
        velocity = (tip - self._tip(previous_q, in_hand)) / dt if previous_q is not None else np.zeros(3)
        flange = self.robot.fk(q, "flange")
        local = self.surface.pose.actInv(tip)
        distance, normal = signed_distance(self.surface.shape.kind, self.surface.shape.size, local)
        force_world = contact_force(-distance, self.surface.pose.rotation @ normal, velocity, STIFFNESS, FRICTION)
        force = flange.rotation.T @ force_world
        torque = np.cross(flange.rotation.T @ (tip - flange.translation), force)
        return force, torque, bool(distance < 0)

    def _loop(self) -> None:
        period = 1.0 / self.state_hz
        next_wake = time.monotonic()
        while self._running:
            self.sim_time += period
            with self.arm._lock:  # the arm's model and data are shared: one thread at a time
                q = self.arm.q.copy()
                force, torque, contact = self.wrench(q, period, self._previous_q)
            self._previous_q = q
            force = force + self.rng.normal(0.0, FORCE_NOISE, 3)
            torque = torque + self.rng.normal(0.0, TORQUE_NOISE, 3)
            self.endpoint.publish("state", {"t": round(self.sim_time, 6), "force": force.tolist(), "torque": torque.tolist(),
                                            "frame": "flange", "contact": contact})  # fmt: skip
            next_wake += period / self.rate
            time.sleep(max(0.0, next_wake - time.monotonic()))

    def close(self) -> None:
        self._running = False
        self._thread.join(1.0)
        self.endpoint.close()
