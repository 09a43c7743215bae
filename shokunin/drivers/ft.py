"""The simulated wrist force/torque sensor: the wrench of a held pen's tip on the true surface, or
of the bending machine's rollers pulling the held wire (:meth:`TrueWorld.turn_roller`).

Bus interface (device ``ft``; docs/bus.md): state at ``state_hz`` (500) of simulated time,
``{"t": s, "force": [N], "torque": [N·m], "frame": "flange", "contact": bool}``: force and
torque on the sensor, in the flange frame, about its origin. The contact model
(``skills/contact.py``) pushes the tip of the pen held (at its true in-hand pose) against the
scene's true surface: stiffness × penetration along the normal, Coulomb friction against sliding.
Noise: Gaussian, 0.35 N and 0.007 N·m (the UR e-series' ±1 N / ±0.02 N·m precision at 3σ).
``trace`` ``{"clear": bool}`` → ``{"points": [[m × 3], ...]}``: the simulation's ground truth of
what was drawn, the true tip's contact points every 0.5 mm (world), cleared on request.

Faults (``shokunin.faults``; ``count`` is the n-th force-mode path), each changing the true world
where the tip is when it fires, so the wrench shows it the way the thesis describes (§3.5.3):

- ``lost_surface``: a gap of ``radius`` in the surface: the force along the pen axis drops;
- ``blocked``: a block ``height`` tall just ahead of the tip: the lateral force rises;
- ``in_hand_slip``: the pen turns ``angle_deg`` in the fingers over ``duration_s``, against the
  tip's motion, about the hand-opening axis (tcp y) — the grip's friction torque ``torque_nm``
  about that axis while it turns, and a changed in-hand pose after;
- ``noise``: noise of ``force_n`` and ``torque_nm`` (1σ) for ``duration_s``.

On MuJoCo (the host's ``engine``) the wrench is its wrist sensor's (tared, the same noise added),
``contact`` whether the held pen touches anything but the pads, and the trace its contacts with
the drawing surface; of the faults ``noise``, and ``blocked``: MuJoCo's block (one per such fault,
parked under the floor) put where the native world puts its own (the host refuses the rest on load).
"""

from __future__ import annotations

import threading

import numpy as np

from shokunin import lazy
from shokunin.bus import DriverEndpoint
from shokunin.drivers.arm import SimArm
from shokunin.drivers.world import TrueWorld
from shokunin.faults import Fault, FaultKind, FaultPlan
from shokunin.messages import Trace, read
from shokunin.runtime.clock import SimClock
from shokunin.scene import SceneObject, Shape
from shokunin.skills.geometry.contact import Distance, contact_force, surface_distance
from shokunin.skills.geometry.transforms import cross3

pin = lazy.load("pinocchio")

STIFFNESS = 5000.0  # N/m: a pen tip with its spring, against a rigid surface
FRICTION = 0.3
FORCE_NOISE, TORQUE_NOISE = 0.35, 0.007
TRACE_STEP = 0.0005  # m between the recorded contact points of the drawn trace


class SimFT:
    def __init__(
        self,
        session,
        arm: SimArm,
        world: TrueWorld,
        clock: SimClock,
        state_hz: float = 500.0,
        cell: str = "sim",
        seed: int = 0,
        faults: FaultPlan | None = None,
        lockstep: bool = False,
        engine=None,
    ):
        self.arm, self.world = arm, world
        self.engine = engine  # a MujocoCell whose wrist sensor this reads, or None: the contact model
        self.robot = arm.robot
        self.faults = faults if faults is not None else FaultPlan()
        self.noise: Fault | None = None
        self.slip: tuple[Fault, float] | None = None  # the slip in progress and its turning direction
        self.rng = np.random.default_rng(seed)
        self.sim_time = 0.0
        self._previous_q: np.ndarray | None = None
        self._running = True
        self._distances: dict[int, tuple[Shape, Distance]] = {}  # id(shape) -> it, its distance model
        if world.surface is not None:
            self._model(world.surface.shape)  # a mesh is read and indexed now, not at the first contact
        self.trace: list[list[float]] = []  # the true tip's contact points, one every TRACE_STEP
        self._trace_lock = threading.Lock()
        self.endpoint = DriverEndpoint(session, "ft", {"trace": self._trace}, cell=cell, lockstep=lockstep, clock=clock)
        clock.every(1.0 / state_hz, self._tick, "ft")

    def _tip(self, q: np.ndarray, in_hand: pin.SE3) -> np.ndarray:
        return (self.robot.fk(q, "tcp") * in_hand).translation  # a pen's frame has its origin at the tip

    def _tip_motion(
        self, q: np.ndarray, dt: float, previous_q: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The held pen's true tip position and velocity, or None when nothing is held."""
        with self.world.lock:
            in_hand = self.world.in_hand
        if in_hand is None:
            return None
        tip = self._tip(q, in_hand)
        return tip, self._velocity(tip, in_hand, dt, previous_q)

    def _velocity(self, tip: np.ndarray, in_hand: pin.SE3, dt: float, previous_q: np.ndarray | None) -> np.ndarray:
        """The tip's velocity from where it was at ``previous_q``, ``dt`` s ago (none: at rest)."""
        return (tip - self._tip(previous_q, in_hand)) / dt if previous_q is not None else np.zeros(3)

    def wrench(
        self, q: np.ndarray, dt: float, previous_q: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Noise-free force and torque in the flange frame at configuration ``q``; the tip's
        sliding velocity comes from ``previous_q``, ``dt`` s before (none: at rest). The tip
        touches the true surface (not where it has a gap) and any block on it. On MuJoCo: its
        wrist sensor's reading, whatever ``q``."""
        if self.engine is not None:
            return self._measured()
        with self.world.lock:
            in_hand, blocks, drag = self.world.in_hand, list(self.world.blocks), self.world.drag
        surface = self.world.surface
        if drag is not None:  # a bend cell: the rollers pull the held wire along the die, at the tcp
            flange, tcp = self.robot.fk(q, "flange"), self.robot.fk(q)
            force = flange.rotation.T @ drag
            return force, cross3(flange.rotation.T @ (tcp.translation - flange.translation), force), False
        if in_hand is None or surface is None:
            return np.zeros(3), np.zeros(3), False
        tip = self._tip(q, in_hand)
        touched = ([] if self.world.in_gap(tip) else [surface]) + blocks
        contacts = []
        for obj in touched:
            distance, normal = self._distance_to(obj, tip)
            if distance < 0:  # only a penetration pushes back (contact_force): the rest cost nothing more
                contacts.append((-distance, normal))
        if not contacts:
            return np.zeros(3), np.zeros(3), False
        velocity = self._velocity(tip, in_hand, dt, previous_q)
        force_world = np.zeros(3)
        for depth, normal in contacts:
            force_world += contact_force(depth, normal, velocity, STIFFNESS, FRICTION)
        flange = self.robot.fk(q, "flange")
        force = flange.rotation.T @ force_world
        torque = cross3(flange.rotation.T @ (tip - flange.translation), force)
        return force, torque, True

    def _measured(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """MuJoCo's wrench on the wrist (tared) and whether the held pen touches anything but the pads."""
        with self.engine.lock:
            force, torque = self.engine.wrench()
            held = self.world.held
            contact = held is not None and len(self.engine.contacts(held)) > 0
        return force, torque, contact

    def _drawn(self) -> np.ndarray:
        """Where the held pen touches the drawing surface on MuJoCo (world, k × 3)."""
        held, surface = self.world.held, self.world.surface
        if held is None or surface is None:
            return np.zeros((0, 3))
        with self.engine.lock:
            return self.engine.contacts(held, {self.engine.geom(surface.name)})

    def _fire(self, q: np.ndarray, dt: float) -> None:
        """Apply the F/T faults due now where the tip is, and the scene faults triggered by the
        stroke drawn (caller holds the arm's lock)."""
        for fault in self.faults.fire("scene", self.sim_time, 0, trigger="stroke"):  # an object moves now
            self.world.apply(fault)
            self.endpoint.publish("fault", {"driver": "scene", **fault.event()})
        fired = self.faults.fire("ft", self.sim_time, self.arm.follows)
        motion = self._tip_motion(q, dt, self._previous_q) if fired else None
        for fault in fired:
            self.endpoint.publish("fault", {"driver": "ft", **fault.event()})
            if fault.kind == FaultKind.NOISE:
                self.noise = fault
            elif motion is None:
                continue  # the rest act on a held pen
            elif fault.kind == FaultKind.LOST_SURFACE:
                self.world.add_gap(motion[0], self._surface_normal(motion[0]), fault.params["radius"])
            elif fault.kind == FaultKind.BLOCKED:
                up = self._surface_normal(motion[0])
                heading = self._heading(q, motion[1])
                along = heading - (heading @ up) * up
                facing = -along / np.linalg.norm(along)  # the face meets the tip
                self.world.add_block(motion[0] - facing * 0.001, facing, up, fault.params["height"])
                if self.engine is not None:  # MuJoCo's block for this fault, from under the floor
                    blocked = [f for f in self.faults.faults if f.kind == FaultKind.BLOCKED]
                    with self.engine.lock:
                        self.engine.place_block(blocked.index(fault), self.world.blocks[-1].pose)
            elif fault.kind == FaultKind.IN_HAND_SLIP:
                ahead = self.robot.fk(q).rotation.T @ self._heading(q, motion[1])  # in the tcp frame
                self.slip = (fault, -1.0 if ahead[0] > 0 else 1.0)  # turning +y moves the tip along +x

    def _heading(self, q: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Where the tip is going: along the force-mode path, else its velocity, else the tcp's x."""
        heading = self.arm.heading()
        if heading is None:
            heading = velocity if np.linalg.norm(velocity) > 1e-9 else self.robot.fk(q).rotation[:, 0]
        return heading / np.linalg.norm(heading)

    def _surface_normal(self, point: np.ndarray) -> np.ndarray:
        """The true surface's outward normal (world) nearest ``point``."""
        return self._distance_to(self.world.surface, point)[1]

    def _distance_to(self, obj: SceneObject, point: np.ndarray) -> tuple[float, np.ndarray]:
        """The signed distance (m) from ``point`` (world) to ``obj`` where it truly is, and its
        outward normal (world) there."""
        distance, normal = self._model(obj.shape)(obj.pose.actInv(point))
        return distance, obj.pose.rotation @ normal

    def _model(self, shape: Shape) -> Distance:
        """A shape's distance model, made once (a mesh's index: a moved object keeps its shape)."""
        if id(shape) not in self._distances:
            self._distances[id(shape)] = shape, surface_distance(shape.kind, shape.size)
        return self._distances[id(shape)][1]

    def _slip_torque(self, period: float) -> np.ndarray:
        """Turn the pen of a slip in progress by one period's share; the grip's torque about the
        hand-opening axis (flange y, as tcp y) while it turns."""
        if self.slip is None:
            return np.zeros(3)
        fault, direction = self.slip
        if not fault.active(self.sim_time):
            self.slip = None
            return np.zeros(3)
        duration = max(fault.params["duration_s"], period)
        self.world.turn_in_hand(direction * np.radians(fault.params["angle_deg"]) * period / duration)
        return np.array([0.0, direction * fault.params["torque_nm"], 0.0])

    def _tick(self, period: float) -> None:
        """One step of the simulation's clock: the wrench now, published."""
        if not self._running:
            return
        self.sim_time += period
        with self.arm.lock:  # the arm's model and data are shared: one thread at a time
            q = self.arm.q.copy()
            self._fire(q, period)
            force, torque, contact = self.wrench(q, period, self._previous_q)
            motion = self._tip_motion(q, period, None) if contact and self.engine is None else None
        self._previous_q = q
        if motion is not None:
            self._record(motion[0])
        elif self.engine is not None:
            for point in self._drawn():
                self._record(point)
        torque = torque + self._slip_torque(period)
        noisy = self.noise is not None and self.noise.active(self.sim_time)
        force = force + self.rng.normal(0.0, self.noise.params["force_n"] if noisy else FORCE_NOISE, 3)
        torque = torque + self.rng.normal(0.0, self.noise.params["torque_nm"] if noisy else TORQUE_NOISE, 3)
        self.endpoint.publish(
            "state",
            {
                "t": round(self.sim_time, 6),
                "force": force.tolist(),
                "torque": torque.tolist(),
                "frame": "flange",
                "contact": contact,
            },
        )

    def _record(self, tip: np.ndarray) -> None:
        with self._trace_lock:
            if not self.trace or np.linalg.norm(tip - self.trace[-1]) >= TRACE_STEP:
                self.trace.append(tip.tolist())

    def _trace(self, request: dict) -> dict:
        """The simulation's ground truth of what was drawn: the tip's contact points (world, m)
        since the last ``{"clear": true}``."""
        clear = read(Trace, request).clear
        with self._trace_lock:
            points = list(self.trace)
            if clear:
                self.trace.clear()
        return {"points": points}

    def close(self) -> None:
        self._running = False
        self.endpoint.close()
