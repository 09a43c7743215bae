"""The simulated arm: executes time-parameterised joint trajectories in simulated real time.

Bus interface (device ``arm``; docs/bus.md):

- ``move`` ``{"times": [s...], "positions": [[rad...]...]}`` → ``{"trajectory": id, "duration_s": T}``.
  The first point must be the arm's current configuration (within 1 mrad); every number a finite
  JSON number (shokunin.messages.Move: never a string or a boolean), at most MAX_POINTS rows and
  MAX_DURATION_S, every point within the joint limits, every step within the velocity limits and
  MAX_ACCELERATION, else an error reply and nothing moves. A new move replaces the one running.
- ``stop`` ``{}`` → ``{"q": [...]}``: the arm holds where it is, and a move or path that arrived
  before it and is still being checked is refused: a stop always wins. Moves and paths are
  checked on a thread of their own, so a stop never waits behind one.
- ``follow``: force mode along a Cartesian path (:meth:`SimArm._follow_path`), at most
  MAX_TOOL_SPEED, MAX_FORCE and MAX_DURATION_S; a step that would turn a joint faster than its limit is slowed
  to it, and one JUMP times faster or more (another IK branch) stops the arm, saying why in the
  state's ``error``.
- ``comply`` ``{"axis": [x, y, z], "stiffness_n_m": k}`` → ``{"complying": true}``: hold where
  the arm stands, yielding along the unit ``axis`` (world) to what pulls the tool, at ``k``
  (MIN_STIFFNESS to MAX_STIFFNESS): admittance, staying where the pull left it once it stops;
  refused while the arm moves, and a move or path is refused while it complies. ``stiffen``
  ``{}`` ends it.
- state, at ``state_hz`` of simulated time: ``{"t": s, "q": [...], "moving": bool,
  "trajectory": id running or last run, "done": id of the last trajectory finished}``.

Simulated time runs at ``rate`` × real time (1 by default, so a tree sees hardware timing).
Lost commands: when the client whose motion is running leaves the bus (its session closes or its
process dies: its liveliness token at ``shokunin/<cell>/clients/<id>`` goes), the arm stops and
holds, and its state's ``error`` says why.

On MuJoCo (the host's ``engine``) the trajectory or force-mode path is the servos' setpoint each
step, and the state reports the joints MuJoCo measures: they lag the setpoint, and a move is done
once they reach its end (within SETTLED, or SETTLE_S after its end).

Faults (``shokunin.faults``): ``reject`` refuses the next move, ``stall`` freezes the motion (a
trajectory or a force-mode path) for ``duration_s`` while the arm still reports moving, and then
it goes on, ``crash`` ends the driver (its liveliness goes).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.bus import MAX_FORCE, MAX_TOOL_SPEED, CommandError, DriverEndpoint
from shokunin.faults import Fault, FaultKind, FaultPlan
from shokunin.messages import (
    Comply,
    ComplyReply,
    Follow,
    FollowReply,
    Move,
    MoveReply,
    StiffenReply,
    StopReply,
    read,
)
from shokunin.runtime.clock import SimClock
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot

pin = lazy.load("pinocchio")

START_TOLERANCE = 1e-3  # rad: how far a trajectory's first point may be from where the arm is
MAX_POINTS = 50_000  # rows of one move or force-mode path (400 s of the planner's 8 ms samples)
MAX_DURATION_S = 600.0  # the longest move or force-mode path: one that never ends reports moving for ever
MAX_ACCELERATION = 15.0  # rad/s², per joint, between two steps of a move (the planner's is 3)
MIN_STIFFNESS, MAX_STIFFNESS = 50.0, 20_000.0  # N/m a compliant hold may yield at
JUMP = 3.0  # × a joint's velocity limit: a force-mode step this fast is a jump, and stops the arm
FORCE_HZ = 500.0  # the compliance loop's rate in force mode, simulated time
ADMITTANCE = 0.02  # m/(N·s): how fast the tool advances per newton of force error
MAX_ADVANCE = 0.02  # m: how far along the tool axis the compliance may move the tool from the path
SETTLED = 5e-4  # rad: on MuJoCo, a move is done once every joint is this near its end ...
SETTLE_S = 0.5  # ... or this long after its end (held off by a contact)


@dataclass(slots=True)
class ForceMotion:
    """A force-mode path being followed: what was asked (fixed), and how far along it the tool is
    (``s``, ``advance``, ``previous``: changed by each compliance step)."""

    id: int  # the trajectory id the reply gave
    positions: np.ndarray  # m, world, k × 3
    lengths: np.ndarray  # m along the path at each point (k)
    rotation: np.ndarray  # the tcp's fixed orientation (3 × 3), or the first of ``orientations``
    speed: float  # m/s
    force: float  # N, along ``axis``
    axis: np.ndarray  # unit, tcp frame: the tool's axis the force is held along
    orientations: np.ndarray | None  # one rotation a point (k × 3 × 3), or None: fixed
    compliant: bool  # false: position control, ``force`` unused
    stroke: int  # the workflow's stroke, and the path's first point in it: faults trigger on these
    first_point: int
    previous: np.ndarray  # the configuration before the last step (the F/T model's velocity)
    s: float = 0.0  # m along the path
    advance: float = 0.0  # m the compliance moved the tool along ``axis`` from the path

    def passed(self) -> int:
        """The index of the last point of the path the tcp has passed."""
        return int(np.searchsorted(self.lengths, self.s, side="right")) - 1

    def orientation(self) -> np.ndarray:
        """The tcp's rotation where the path is now: fixed, or turned between the points'
        ``orientations`` in proportion to the way along the segment (geodesic interpolation)."""
        turns = self.orientations
        if turns is None:
            return self.rotation
        k = min(self.passed(), len(turns) - 2)
        span = self.lengths[k + 1] - self.lengths[k]
        share = float(np.clip((self.s - self.lengths[k]) / span, 0.0, 1.0)) if span > 0 else 1.0
        return turns[k] @ pin.exp3(share * pin.log3(turns[k].T @ turns[k + 1]))


class SimArm:
    """The arm's simulated backend and its bus endpoint; runs its own control thread."""

    def __init__(
        self,
        session,
        robot: Robot,
        q0: np.ndarray,
        clock: SimClock,
        state_hz: float = 250.0,
        cell: str = "sim",
        faults: FaultPlan | None = None,
        lockstep: bool = False,
        engine=None,
    ):
        self.robot = robot
        self.engine = engine  # a MujocoCell whose servos follow the setpoint, or None: the arm is where it is told
        self.faults = faults if faults is not None else FaultPlan()
        self.moves = 0  # move commands served, for count-triggered faults
        self.stopped_at = -np.inf  # when the last stop was served (monotonic clock)
        self.follows = 0  # force-mode paths started, for the F/T sensor's count-triggered faults
        self.stall: Fault | None = None
        self._reject_next = False
        self._error = ""  # why the last force-mode motion stopped early, if it did
        self.ft = None  # the F/T model, for force mode; set by the driver host
        self._follow: ForceMotion | None = None  # the force-mode motion running
        self.setpoint = np.array(q0, dtype=float)  # where the motion tells the arm to be
        self.q = q0
        self.sim_time = 0.0
        self.lock = threading.Lock()  # guards the state and the model's data: the F/T loop steps under it too
        self._trajectory: tuple[int, float, np.ndarray, np.ndarray] | None = None  # id, start time, times, positions
        self._last_id = 0
        self._done = 0
        self._running = True
        self.world = None  # the true world, whose pulls a compliant hold yields to; set by the driver host
        self._compliance: dict[str, Any] | None = None  # the hold yielding along an axis: its anchor, axis, stiffness
        commands = {
            "move": self._move,
            "stop": self._stop,
            "follow": self._follow_path,
            "comply": self._comply,
            "stiffen": self._stiffen,
        }
        self.endpoint = DriverEndpoint(
            session,
            "arm",
            commands,
            cell=cell,
            faults=self.faults,
            background=frozenset({"move", "follow"}),
            lockstep=lockstep,
            clock=clock,
        )
        self._commander: str | None = None  # the client whose motion is running
        self.endpoint.watch_clients(self._client_lost)
        clock.every(1.0 / state_hz, self._tick, "arm")

    @property
    def q(self) -> np.ndarray:
        """Where the arm is (rad)."""
        return self._q

    @q.setter
    def q(self, q: np.ndarray) -> None:
        """Put the arm at ``q``, at rest and holding there (the start; a test's): its setpoint too,
        and on MuJoCo its joints."""
        self._q, self.setpoint = np.array(q, dtype=float), np.array(q, dtype=float)
        if self.engine is not None:
            with self.engine.lock:
                self.engine.reset(self._q)

    def configuration(self) -> np.ndarray:
        """The joint positions now (a copy, read under the lock)."""
        with self.lock:
            return self.q.copy()

    def _fire(self) -> None:
        """Apply the arm faults due now (caller holds the lock); each is published, and so
        journaled, as it fires. A reject refuses the next move, whenever it fired."""
        for fault in self.faults.fire("arm", self.sim_time, self.moves):
            self.endpoint.publish("fault", {"driver": "arm", **fault.event()})
            if fault.kind == FaultKind.REJECT:
                self._reject_next = True
            elif fault.kind == FaultKind.STALL:
                self.stall = fault
            elif fault.kind == FaultKind.CRASH:
                self.endpoint.withdraw()  # gone from the bus at once, before any reply
                self._running = False  # and the control loop ends

    def _move(self, request: dict[str, Any]) -> dict[str, Any]:
        """Check every number of the trajectory before anything moves (finite, bounded in size,
        within the position, velocity and acceleration limits); a stop served meanwhile wins."""
        with self.lock:
            self.moves += 1
            self._fire()
            if not self._running:
                raise CommandError("refused: the arm crashed (injected fault 'crash')", lost=True)
            if self._reject_next:
                self._reject_next = False
                raise CommandError("refused: protective stop (injected fault 'reject')")
        times, positions = self._checked_trajectory(request)
        with self.lock:
            if self._stopped_since(request):
                raise CommandError("refused: a stop came after this move; nothing moved")
            if self._compliance is not None:
                raise CommandError("refused: the arm holds compliant (stiffen first)")
            if np.max(np.abs(positions[0] - self.q)) > START_TOLERANCE:
                raise CommandError(
                    f"the trajectory starts {np.max(np.abs(positions[0] - self.q)):.4f} rad away from the arm"
                )
            self._last_id += 1
            self._trajectory = (self._last_id, self.sim_time, times, positions)
            self._follow, self.faults.position = None, None  # a move ends force mode
            self._commander, self._error = request.get("client"), ""
            return MoveReply(trajectory=self._last_id, duration_s=float(times[-1])).model_dump()

    def _checked_trajectory(self, request: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """A move's times and positions, every number checked; CommandError naming the first fault."""
        move = read(Move, request)
        times, positions = move.times, move.positions
        if positions.shape != (len(times), self.robot.nq) or not 2 <= len(times) <= MAX_POINTS:
            raise CommandError(
                f"expected 2 to {MAX_POINTS} times and as many rows of {self.robot.nq} joint positions; nothing moved"
            )
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise CommandError("times must start at 0 and increase; nothing moved")
        if times[-1] > MAX_DURATION_S:
            raise CommandError(f"a move of {times[-1]:g} s, over the limit of {MAX_DURATION_S:g} s; nothing moved")
        outside = np.flatnonzero(np.any((positions < self.robot.lower) | (positions > self.robot.upper), axis=1))
        if len(outside):
            row = positions[outside[0]]
            joint = int(np.argmax(np.maximum(self.robot.lower - row, row - self.robot.upper)))
            raise CommandError(
                f"point {outside[0]} puts joint {joint} at {row[joint]:.3f} rad, outside "
                f"[{self.robot.lower[joint]:.3f}, {self.robot.upper[joint]:.3f}]; nothing moved"
            )
        steps = np.diff(times)
        velocities = np.diff(positions, axis=0) / steps[:, None]
        too_fast = np.flatnonzero(np.any(np.abs(velocities) > self.robot.velocity_limit * 1.001, axis=1))
        if len(too_fast):
            joint = int(np.argmax(np.abs(velocities[too_fast[0]]) / self.robot.velocity_limit))
            raise CommandError(
                f"step {too_fast[0]} moves joint {joint} at {abs(velocities[too_fast[0], joint]):.2f} rad/s, "
                f"over its limit of {self.robot.velocity_limit[joint]:.2f}; nothing moved"
            )
        accelerations = np.abs(np.diff(velocities, axis=0)) / ((steps[1:] + steps[:-1]) / 2)[:, None]
        jerky = np.flatnonzero(np.any(accelerations > MAX_ACCELERATION, axis=1))
        if len(jerky):
            joint = int(np.argmax(accelerations[jerky[0]]))
            raise CommandError(
                f"point {jerky[0] + 1} accelerates joint {joint} at {accelerations[jerky[0], joint]:.1f} rad/s², "
                f"over {MAX_ACCELERATION:g}; nothing moved"
            )
        return times, positions

    def _stopped_since(self, request: dict[str, Any]) -> bool:
        """Whether a stop was served after ``request`` arrived (caller holds the lock)."""
        return self.stopped_at >= request.get("received_s", time.monotonic())

    def _client_lost(self, client: str) -> None:
        """Lost commands: the client whose motion runs has left the bus, so the arm stops."""
        with self.lock:
            if client == self._commander and (self._trajectory is not None or self._follow is not None):
                self._trajectory, self._follow, self.faults.position = None, None, None
                self.setpoint = self.q.copy()
                self._error = "stopped: the client commanding the motion left the bus"

    def _comply(self, request: dict[str, Any]) -> dict[str, Any]:
        """Hold where the arm stands, yielding along ``axis`` (world, a unit vector) to what pulls
        the tool at ``stiffness_n_m``: admittance, as the bend tree holds a wire the rollers drag."""
        comply = read(Comply, request)
        direction, stiffness = comply.axis, comply.stiffness_n_m
        if direction.shape != (3,):
            raise CommandError(f"comply: axis must be 3 finite numbers, got {len(direction)}")
        if not MIN_STIFFNESS <= stiffness <= MAX_STIFFNESS:
            raise CommandError(
                f"comply: stiffness_n_m must lie in [{MIN_STIFFNESS}, {MAX_STIFFNESS}], got {stiffness!r}"
            )
        if not 0.99 < np.linalg.norm(direction) < 1.01:
            raise CommandError(f"comply: axis must be a unit vector, got length {np.linalg.norm(direction):.3f}")
        with self.lock:
            if self._trajectory is not None or self._follow is not None:
                raise CommandError("comply: the arm is moving")
            self._compliance = {"anchor": self.robot.fk(self.q), "axis": direction / np.linalg.norm(direction)}
        if self.world is not None:
            with self.world.lock:
                self.world.compliance, self.world.yielded = (self._compliance["axis"], float(stiffness)), 0.0
        return ComplyReply(complying=True).model_dump()

    def _stiffen(self, request: dict[str, Any]) -> dict[str, Any]:
        """End a compliant hold: the arm holds where it stands."""
        with self.lock:
            self._compliance = None
        if self.world is not None:
            with self.world.lock:
                self.world.compliance = None
        return StiffenReply(complying=False).model_dump()

    def _yield(self) -> None:
        """One step of a compliant hold (caller holds the lock): the tool where the pull it
        yielded to puts it, along the hold's axis from its anchor."""
        hold = self._compliance
        with self.world.lock:
            yielded = self.world.yielded
        target = pin.SE3(hold["anchor"].rotation, hold["anchor"].translation + hold["axis"] * yielded)
        result = solve_ik(self.robot, target, self.setpoint, options=IKOptions(restarts=0, max_iterations=20))
        if result.success:
            self.setpoint = result.q

    def _stop(self, request: dict[str, Any]) -> dict[str, Any]:
        """Hold where the arm is; a move or path that came before and is still being checked is
        refused (a stop wins)."""
        with self.lock:
            self.stopped_at = time.monotonic()
            self._trajectory = None
            self._follow = None
            self.faults.position = None
            self.setpoint = self.q.copy()
            return StopReply(q=self.q.tolist()).model_dump()

    def _follow_path(self, request: dict[str, Any]) -> dict[str, Any]:
        """Force mode: the tcp follows ``positions`` (m, world, one row a point) with the fixed
        ``orientation`` (3 × 3 rows), or turning through ``orientations`` (one a point), at
        ``speed`` m/s, while along ``axis`` (the direction from
        the tool to the tip in the tcp frame: a side-held pen's axis; default the tcp's z) a
        compliance loop at 500 Hz holds the contact force at ``force`` N (the role of a UR's
        force mode); with ``compliant`` false the path is followed as planned (position control,
        ``force`` unused). The path is points ``first_point``… of stroke ``stroke`` of the workflow
        (default: the n-th path is stroke n − 1, from point 0): the position that faults can
        trigger on."""
        path = read(Follow, request)
        positions, rotation, speed, force = path.positions, path.orientation, path.speed, path.force
        stroke = path.stroke if path.stroke is not None else self.follows
        first_point, axis, turns, compliant = path.first_point, path.axis, path.orientations, path.compliant
        if axis.shape != (3,) or np.linalg.norm(axis) < 1e-9:
            raise CommandError(f"axis must be a non-zero 3-vector, got {request.get('axis')!r}")
        if positions.shape[1:] != (3,) or not 2 <= len(positions) <= MAX_POINTS:
            raise CommandError(f"positions must be k x 3, 2 <= k <= {MAX_POINTS}; nothing moved")
        if turns is not None and turns.shape != (len(positions), 3, 3):
            raise CommandError(
                f"orientations must be one 3 x 3 rotation per point ({len(positions)}), got shape {turns.shape}"
            )
        if turns is None and rotation.shape != (3, 3):
            raise CommandError(f"orientation must be 3 x 3, got shape {rotation.shape}; nothing moved")
        if not _rotations(rotation if turns is None else turns):
            raise CommandError("orientation(s) must be rotation matrices (orthonormal, determinant 1); nothing moved")
        if turns is not None:
            rotation = turns[0]
        if not (0 < speed <= MAX_TOOL_SPEED and 0 <= force <= MAX_FORCE):
            raise CommandError(
                f"speed must be in (0, {MAX_TOOL_SPEED}] m/s and force in [0, {MAX_FORCE:g}] N "
                f"(got {speed}, {force}); nothing moved"
            )
        if self.ft is None:
            raise CommandError("no force/torque sensor to close the loop on")
        lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
        if lengths[-1] / speed > MAX_DURATION_S:
            raise CommandError(
                f"a path of {lengths[-1] / speed:g} s at {speed:g} m/s, over the limit of {MAX_DURATION_S:g} s; "
                "nothing moved"
            )
        with self.lock:
            if self._stopped_since(request):
                raise CommandError("refused: a stop came after this path; nothing moved")
            if self._compliance is not None:
                raise CommandError("refused: the arm holds compliant (stiffen first)")
            start = solve_ik(self.robot, pin.SE3(rotation, positions[0]), self.q, options=IKOptions(restarts=0))
            if not start.success or np.max(np.abs(start.q - self.q)) > 0.05:
                raise CommandError("the path does not start at the tool's pose (move there first)")
            self._last_id += 1
            self.follows += 1
            self._trajectory, self._error, self._commander = None, "", request.get("client")
            self._follow = ForceMotion(
                id=self._last_id,
                positions=positions,
                lengths=lengths,
                rotation=rotation,
                speed=speed,
                force=force,
                axis=axis / np.linalg.norm(axis),
                orientations=turns,
                compliant=compliant,
                stroke=stroke,
                first_point=first_point,
                previous=self.setpoint.copy(),
            )
            self.faults.position = (stroke, first_point)
            return FollowReply(trajectory=self._last_id, duration_s=float(lengths[-1] / speed)).model_dump()

    def heading(self) -> np.ndarray | None:
        """The unit direction the tcp moves along its force-mode path now (caller holds the
        lock), or None when not in force mode."""
        follow = self._follow
        if follow is None:
            return None
        k = min(follow.passed() + 1, len(follow.positions) - 1)
        step = follow.positions[k] - follow.positions[k - 1]
        return step / np.linalg.norm(step)

    def _force_step(self, dt: float) -> None:
        """One compliance step (caller holds the lock): advance along the path, push along the
        tool axis by the force error, solve IK from the current configuration."""
        follow = self._follow
        follow.s = min(follow.s + follow.speed * dt, follow.lengths[-1])
        self.faults.position = (follow.stroke, follow.first_point + follow.passed())
        if follow.compliant:
            force, _, _ = self.ft.wrench(self.setpoint, dt, follow.previous)
            contact = (
                -force @ follow.axis
            )  # the surface pushes the tip back towards the tool (flange and tcp axes agree)
            step = ADMITTANCE * (follow.force - contact) * dt
            follow.advance = float(np.clip(follow.advance + step, -MAX_ADVANCE, MAX_ADVANCE))
        point = np.array([np.interp(follow.s, follow.lengths, follow.positions[:, i]) for i in range(3)])
        rotation = follow.orientation()
        target = pin.SE3(rotation, point + rotation @ follow.axis * follow.advance)
        result = solve_ik(self.robot, target, self.setpoint, options=IKOptions(restarts=0, max_iterations=20))
        if not result.success:
            self._follow, self._error = None, f"force mode stopped: the path left the arm's reach ({result.reason})"
            self.faults.position = None
            return
        step = result.q - self.setpoint
        over = float(np.max(np.abs(step) / (self.robot.velocity_limit * dt)))
        if over > JUMP:  # another IK branch, or a path far too fast: stop rather than fling the arm
            joint = int(np.argmax(np.abs(step) / self.robot.velocity_limit))
            self._follow, self.faults.position = None, None
            self._error = (
                f"force mode stopped: joint {joint} would turn at {abs(step[joint]) / dt:.1f} rad/s, "
                f"{over:.0f} x its limit of {self.robot.velocity_limit[joint]:.2f}"
            )
            return
        if over > 1.0:  # a little too fast: the joints go at their limits, the tool lags a step behind
            step = step / over
        follow.previous, self.setpoint = self.setpoint, self.setpoint + step
        if follow.s >= follow.lengths[-1]:
            self._done, self._follow = follow.id, None
            self.faults.position = None

    def _step(self, dt: float) -> dict[str, Any]:
        with self.lock:
            self.sim_time += dt
            self._fire()
            stalled = self.stall is not None and self.stall.active(self.sim_time)
            substeps = max(1, round(FORCE_HZ * dt))
            for _ in range(substeps):
                if self._follow is not None and not stalled:  # stalled: the tool stands where it is on the path
                    self._force_step(dt / substeps)
            if self._compliance is not None and self.world is not None:
                self._yield()
            if stalled and self._trajectory is not None:
                number, start, times, positions = self._trajectory
                self._trajectory = (number, start + dt, times, positions)  # the motion makes no progress
            elif self._trajectory is not None:
                number, start, times, positions = self._trajectory
                elapsed = self.sim_time - start
                if elapsed >= times[-1]:
                    self.setpoint = positions[-1].copy()
                    if self._arrived(elapsed - times[-1]):
                        self._trajectory, self._done = None, number
                else:
                    k = int(np.searchsorted(times, elapsed, side="right")) - 1
                    share = (elapsed - times[k]) / (times[k + 1] - times[k])
                    self.setpoint = positions[k] + share * (positions[k + 1] - positions[k])
            self._q = self._servo()
            return {
                "t": round(self.sim_time, 6),
                "q": self.q.tolist(),
                "moving": self._trajectory is not None or self._follow is not None,
                "trajectory": self._trajectory[0] if self._trajectory else self._last_id,
                "done": self._done,
                "error": self._error,
                "path_point": self._follow.passed() if self._follow is not None else -1,
            }

    def _arrived(self, late: float) -> bool:
        """Whether a trajectory ``late`` s past its end is done: at once when the arm is where it
        is told; on MuJoCo once the joints are within SETTLED of the end, or SETTLE_S late."""
        return self.engine is None or late >= SETTLE_S or float(np.max(np.abs(self.q - self.setpoint))) < SETTLED

    def _servo(self) -> np.ndarray:
        """Where the arm is now: the setpoint, or on MuJoCo where its servos, given the setpoint
        for the next step, have it (caller holds the lock)."""
        if self.engine is None:
            return self.setpoint.copy()
        with self.engine.lock:
            self.engine.set_arm_target(self.setpoint)
            return self.engine.arm_q()

    def _tick(self, dt: float) -> None:
        """One step of the simulation's clock: move, then publish the state."""
        if not self._running:
            return  # crashed: nothing moves or publishes
        state = self._step(dt)
        if self._running:
            self.endpoint.publish("state", state)
        else:
            self.endpoint.close()  # crashed now: the liveliness token goes

    def close(self) -> None:
        self._running = False
        self.endpoint.close()


def _rotations(matrices: np.ndarray) -> bool:
    """Whether ``matrices`` (3 x 3, or k x 3 x 3) are all finite rotations."""
    r = np.asarray(matrices).reshape(-1, 3, 3)
    if not np.isfinite(r).all():
        return False
    orthonormal = np.allclose(np.einsum("kij,kil->kjl", r, r), np.eye(3), atol=1e-6)
    return bool(orthonormal and np.all(np.linalg.det(r) > 0))
