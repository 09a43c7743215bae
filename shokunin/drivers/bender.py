"""The bending machine's driver: the bus device ``bender`` speaking CiA 402 to its stepper drive
through canopen over python-can — the simulated drive (:mod:`shokunin.drivers.stepper_drive`) on
a virtual bus, or a real one on SocketCAN. It is the drive's CANopen master: NMT, SDO for
modes and parameters, RPDO1 for the controlword and target, TPDO1 for the statusword and
position, the drive's heartbeat and EMCY.

Bus interface (device ``bender``; docs/bus.md, docs/bender.md):

- ``home`` ``{}`` → ``{"motion": id}``: the drive enabled and homed on the photo-interrupter
  (method 19); the roller's angle counts from the machine's zero from then on.
- ``bend`` ``{"angle_deg": a, "speed_deg_s": v}`` → ``{"motion": id, "from_deg": a0,
  "angle_deg": a1}``: the roller turned to ``a`` degrees from the zero (within ±ANGLE_LIMIT_DEG;
  homed first) to the machine's step (STEP_DEG: it goes to ``a1``, the nearest multiple), at
  ``v`` (default DEFAULT_SPEED_DEG_S, from MIN_SPEED_DEG_S to MAX_SPEED_DEG_S).
- ``retract`` ``{}`` → ``{"motion": id}``: the roller back to where the last bend began, off the
  wire, which springs back.
- ``stop`` ``{}`` → ``{"angle_deg": a}``: quick stop (the drive brakes on its ramp and disables);
  the motion running fails.
- ``reset`` ``{}`` → ``{"motion": id}``: a fault reset, then homing again.
- state at ``state_hz``: ``{"t", "drive": CiA 402 state, "statusword", "angle_deg",
  "torque_permille": the drive's torque (6077h, ‰ of its rated), "peak_torque_permille": the most
  of it during the motion running or last (what a bend's load was), "homed",
  "moving", "motion": id running or last, "done": id finished last, "failed": id, "error": why,
  "fault": the drive's error code (e.g. "8611h") or null, "answering": whether the drive answers
  its SDOs, "can": the controller's error state, ``error-active`` or ``error-passive``}``.

A motion fails, naming why, on EMCY (a stall's following error: at its next state the driver
resets the fault and homes again, and says so in ``error``), a homing error, a stop, or a lost heartbeat:
the drive's heartbeat missing for HEARTBEAT_TIMEOUT_S ends the driver, whose liveliness goes,
so the run stops naming ``bender``.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from shokunin import lazy
from shokunin.bus import CommandError, DriverEndpoint
from shokunin.drivers import cia402
from shokunin.drivers.canbus import NOTIFIER_CYCLE_S, CanLink
from shokunin.drivers.cia402 import State
from shokunin.drivers.stepper_drive import EDS
from shokunin.messages import Bend, BenderStopReply, BendReply, HomeReply, ResetReply, RetractReply, read

can = lazy.load("can")
canopen = lazy.load("canopen")

COUNTS_PER_DEG = 100  # the drive's position unit: 0.01° of the roller (docs/bender.md)
STEP_DEG = 2.0  # the machine bends in steps of this (docs/reference.md): a bend's angle is rounded to one
ANGLE_LIMIT_DEG = 150.0  # the roller's travel either way from the zero the driver allows (the drive stops at 160°)
DEFAULT_SPEED_DEG_S = Bend.model_fields["speed_deg_s"].default  # a bend request's, and a retract's
MIN_SPEED_DEG_S, MAX_SPEED_DEG_S = 1.0, 90.0
HEARTBEAT_MS = 50  # the drive's heartbeat period the driver sets (1017h)
HEARTBEAT_TIMEOUT_S = 0.15  # no heartbeat for this long: the drive is lost
SDO_TIMEOUT_S = 1.0  # an SDO answer later than this: the drive does not answer
WATCH_S = 0.02  # how often the heartbeat watch looks (wall time)
STARVED_S = 0.1  # the watch woke this late: the process did not run meanwhile
NMT_OPERATIONAL = 5  # a heartbeat's state byte
EMCY_REASONS = {0x8611: "following error: the roller stalled"}


class Bender:
    """The bender driver on ``session``: CANopen master of the drive at ``link`` (its CAN bus and
    node id); publishes on ``clock`` (the cell's, simulated, or wall time for
    a real drive). ``can_log``: a file python-can's logger writes every frame to (.asc, .blf,
    .log, .csv…). In ``lockstep`` each state is read from the drive first (an SDO answer comes
    after every TPDO it sent before it), so the run sees the drive as it is at that instant."""

    def __init__(
        self,
        session,
        clock,
        link: CanLink,
        state_hz: float = 50.0,
        cell: str = "sim",
        faults=None,
        lockstep: bool = False,
        can_log: str | None = None,
    ):
        self.clock, self.lockstep = clock, lockstep
        self.lock = threading.RLock()  # the driver's state
        self.bus_lock = threading.RLock()  # one SDO exchange or RPDO at a time
        self.statusword, self.counts = 0, 0  # the drive's, from TPDO1 (or read, in lockstep)
        self.torque = self.peak_torque = 0  # ‰ of rated: the drive's now (TPDO1), and its most this motion
        self.homed = False
        self.motion: dict[str, Any] | None = None  # the one running: id, kind, target (counts)
        self.last_id, self.done, self.failed = 0, 0, 0
        self.error: str | None = None
        self.fault_code: int | None = None
        self.bend_from = 0  # counts: where the last bend began
        self.heartbeat_at = clock.now()  # on the driver's clock: the cell's simulated one, or real time
        self.beat_operational = False  # a heartbeat said the drive is NMT operational
        self.left_operational: int | None = None  # the NMT state of a heartbeat after that, not operational
        self.lost = False
        self.endpoint: DriverEndpoint | None = None  # on the bus once the drive answered
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        self.controller = ErrorCounter()
        self.network.listeners.append(self.controller)
        self.logger = can.Logger(can_log) if can_log else None
        if self.logger is not None:
            self.network.listeners.append(self.logger)
        self.node = self.network.add_node(link.node, canopen.import_od(str(EDS), link.node))
        self.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        self.network.connect(**link.options(), receive_own_messages=self.logger is not None)
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        self.node.tpdo[1].add_callback(self._status)
        self.node.nmt.add_heartbeat_callback(self._heartbeat)
        self.node.emcy.add_callback(self._emcy)
        self.recover = False  # an EMCY came: reset the drive and home it again, at the next tick
        self.answering = True  # the drive answered its last SDO, or sent a TPDO since (a CAN timeout: not)
        try:
            self.node.sdo[0x1017].raw = HEARTBEAT_MS
            self.node.nmt.state = "OPERATIONAL"
            self._read_status()
        except (canopen.SdoCommunicationError, can.CanError) as exc:
            self.network.disconnect()
            where = f"node {link.node} on {link.interface} {link.channel}"
            raise ConnectionError(f"no CANopen drive answers at {where}: {exc}") from None
        self.heartbeat_at = clock.now()
        self.endpoint = DriverEndpoint(
            session,
            "bender",
            {
                "home": self._home,
                "bend": self._bend,
                "retract": self._retract,
                "stop": self._stop,
                "reset": self._reset,
            },
            cell=cell,
            faults=faults,
            lockstep=lockstep,
            clock=clock,
        )
        if not lockstep:  # in lockstep each state's barrier checks it (_tick)
            threading.Thread(target=self._watch, name="bender-heartbeat", daemon=True).start()
        clock.every(1.0 / state_hz, self._tick, "bender")

    # -- commands -------------------------------------------------------------------------------

    def _home(self, request: dict[str, Any]) -> dict[str, Any]:
        return HomeReply(motion=self._start_homing()).model_dump()

    def _bend(self, request: dict[str, Any]) -> dict[str, Any]:
        bend = read(Bend, request)
        angle, speed = bend.angle_deg, bend.speed_deg_s
        if abs(angle) > ANGLE_LIMIT_DEG:
            raise CommandError(f"bend: angle_deg {angle} is beyond the roller's ±{ANGLE_LIMIT_DEG}°")
        if not MIN_SPEED_DEG_S <= speed <= MAX_SPEED_DEG_S:
            raise CommandError(f"bend: speed_deg_s {speed} is not in [{MIN_SPEED_DEG_S}, {MAX_SPEED_DEG_S}]")
        if not self.homed:
            raise CommandError("bend: the bender is not homed (home first)")
        with self.lock:
            self.bend_from = self.counts
        stepped = round(angle / STEP_DEG) * STEP_DEG
        motion = self._move(round(stepped * COUNTS_PER_DEG), speed, "bend")
        return BendReply(motion=motion, from_deg=self.bend_from / COUNTS_PER_DEG, angle_deg=stepped).model_dump()

    def _retract(self, request: dict[str, Any]) -> dict[str, Any]:
        if not self.homed:
            raise CommandError("retract: the bender is not homed (home first)")
        return RetractReply(motion=self._move(self.bend_from, DEFAULT_SPEED_DEG_S, "retract")).model_dump()

    def _stop(self, request: dict[str, Any]) -> dict[str, Any]:
        self._control(cia402.QUICK_STOP_COMMAND)
        self._fail("stopped (quick stop)")
        return BenderStopReply(angle_deg=self.counts / COUNTS_PER_DEG).model_dump()

    def _reset(self, request: dict[str, Any]) -> dict[str, Any]:
        self._fault_reset()
        return ResetReply(motion=self._start_homing()).model_dump()

    # -- CiA 402 --------------------------------------------------------------------------------

    def _sdo(self, index: int, value: int | None = None, subindex: int | None = None) -> int:
        """Read (or write ``value`` to) an object by SDO; CommandError when the drive refuses or
        does not answer. One at a time: canopen's SDO client is not for several threads."""
        entry = self.node.sdo[index] if subindex is None else self.node.sdo[index][subindex]
        with self.bus_lock:
            return self._sdo_now(entry, index, value)

    def _sdo_now(self, entry, index: int, value: int | None) -> int:
        try:
            if value is None:
                return entry.raw
            entry.raw = value
            return value
        except canopen.SdoAbortedError as exc:
            raise CommandError(f"the drive refused {index:04X}h = {value}: {exc}") from None
        except (canopen.SdoCommunicationError, can.CanError) as exc:
            raise CommandError(f"the drive does not answer (SDO {index:04X}h): {exc}") from None

    def _read_status(self) -> None:
        statusword, counts = self._sdo(0x6041), self._sdo(0x6064)
        with self.lock:
            self.statusword, self.counts = statusword, counts
        self._check_motion()

    def _state(self) -> State:
        return cia402.state_of(self.statusword)

    def _control(self, word: int, target: int | None = None) -> None:
        """A controlword (and target) in RPDO1."""
        with self.bus_lock:
            rpdo = self.node.rpdo[1]
            rpdo["Controlword"].raw = word
            rpdo["Target position"].raw = self.counts if target is None else target
            rpdo.transmit()

    def _enable(self) -> None:
        """Through the state machine to operation enabled; CommandError from fault."""
        self._read_status()
        state = self._state()
        if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            raise CommandError(f"the drive is in fault ({self._fault_name()}): reset it first")
        path = {
            State.SWITCH_ON_DISABLED: (cia402.SHUTDOWN, cia402.SWITCH_ON_COMMAND, cia402.ENABLE),
            State.READY_TO_SWITCH_ON: (cia402.SWITCH_ON_COMMAND, cia402.ENABLE),
            State.SWITCHED_ON: (cia402.ENABLE,),
            State.QUICK_STOP_ACTIVE: (cia402.ENABLE,),
        }.get(state, ())
        for word in path:
            self._sdo(0x6040, word)
        self._read_status()
        if self._state() != State.OPERATION_ENABLED:
            raise CommandError(f"the drive did not enable: it is {self._state().title}")

    def _begin(self, kind: str, target: int | None, keep_error: bool = False) -> int:
        """A new motion, not armed yet: what the drive said before it took the motion (a homing
        attained, a target reached) does not end it. ``keep_error``: the state goes on saying
        why the last one failed (the driver's own homing after a stall)."""
        with self.lock:
            if self.motion is not None:
                self._fail(f"replaced by a {kind}")
            self.last_id += 1
            self.motion = {"id": self.last_id, "kind": kind, "target": target, "armed": False}
            self.peak_torque = 0
            if not keep_error:
                self.error = None
            return self.last_id

    def _arm(self, motion: int) -> None:
        """The drive took ``motion`` (its answer came after every TPDO it sent before): its
        status from now on ends it."""
        with self.lock:
            if self.motion is not None and self.motion["id"] == motion:
                self.motion["armed"] = True
        self._read_status()

    def _started(self, motion: int, start) -> int:
        """``start()`` the drive on ``motion``; a failure to do so fails the motion (and stops
        the roller, if the drive hears) before it is raised."""
        try:
            start()
        except Exception:
            self._fail("the drive did not take it")
            try:
                self._control(cia402.QUICK_STOP_COMMAND)
            except can.CanError:
                pass
            raise
        self._arm(motion)
        return motion

    def _start_homing(self, after_fault: bool = False) -> int:
        """Homing (method 19) started; its motion's id. ``after_fault``: the driver's own,
        which keeps the failed motion's error in the state."""
        self._enable()
        self._sdo(0x6060, cia402.HOMING)
        self._sdo(0x6098, 19)
        with self.lock:
            self.homed = False
        motion = self._begin("home", None, keep_error=after_fault)

        def start() -> None:
            self._sdo(0x6040, cia402.ENABLE | cia402.NEW_SETPOINT)  # starts homing
            self._sdo(0x6040, cia402.ENABLE)

        return self._started(motion, start)

    def _move(self, target: int, speed_deg_s: float, kind: str) -> int:
        self._enable()
        self._sdo(0x6060, cia402.PROFILE_POSITION)
        self._sdo(0x6081, round(speed_deg_s * COUNTS_PER_DEG))
        motion = self._begin(kind, target)

        def start() -> None:
            self._control(cia402.ENABLE | cia402.NEW_SETPOINT, target)
            if not self._sdo(0x6041) & cia402.SETPOINT_ACKNOWLEDGE:  # answered after the RPDO: taken, or refused
                raise CommandError(f"{kind}: the drive did not take the set-point {target / COUNTS_PER_DEG}°")
            self._control(cia402.ENABLE, target)

        return self._started(motion, start)

    def _fault_reset(self) -> None:
        self._sdo(0x6040, 0)
        self._sdo(0x6040, cia402.FAULT_RESET)
        self._sdo(0x6040, 0)
        with self.lock:
            self.fault_code = None
        self._read_status()

    def _fault_name(self) -> str:
        code = self.fault_code if self.fault_code is not None else self._sdo(0x603F)
        return f"{code:04X}h" + (f", {EMCY_REASONS[code]}" if code in EMCY_REASONS else "")

    # -- what the drive says --------------------------------------------------------------------

    def _status(self, tpdo) -> None:
        """TPDO1 (on the CAN thread): the statusword, position and torque; the drive answers again."""
        with self.lock:
            self.statusword, self.counts = tpdo["Statusword"].raw, tpdo["Position actual value"].raw
            self.torque = tpdo["Torque actual value"].raw
            if self.motion is not None and self.motion["armed"]:
                self.peak_torque = max(self.peak_torque, abs(self.torque))
            self.answering = True
        self._check_motion()

    def _check_motion(self) -> None:
        """The running motion done (target reached there; homing attained) or failed (homing
        error); either is published at once, outside lockstep (in it, at the next state)."""
        with self.lock:
            motion, word = self.motion, self.statusword
            if motion is None or not motion["armed"] or cia402.state_of(word) != State.OPERATION_ENABLED:
                return
            reached = word & cia402.TARGET_REACHED  # the roller within the position window of the target
            if motion["kind"] == "home":
                if word & cia402.HOMING_ERROR:
                    self._fail("homing found no photo-interrupter edge")
                elif reached and word & cia402.HOMING_ATTAINED:
                    self.homed = True
                    self.done, self.motion = motion["id"], None
            elif reached:
                self.done, self.motion = motion["id"], None
            ended = self.motion is None
        if ended and not self.lockstep and self.endpoint is not None:
            self.endpoint.publish("state", self.state())

    def _fail(self, why: str) -> None:
        with self.lock:
            if self.motion is not None:
                self.failed, self.motion = self.motion["id"], None
                self.error = why

    def _emcy(self, error) -> None:
        """EMCY (on the CAN thread): the motion fails; a stall's recovery (reset, home) comes at
        the next tick, on the clock's thread."""
        if error.code == 0:
            return  # error reset
        with self.lock:
            self.fault_code = error.code
            self.homed = False
        if error.code in EMCY_REASONS:  # a stall: the driver may reset it and home again
            why = EMCY_REASONS[error.code]
            self._fail(f"EMCY {error.code:04X}h ({why}); the driver resets the drive and homes it again")
            self.recover = True
        else:  # a fault it does not know: the drive stays in fault until someone resets it
            self._fail(f"EMCY {error.code:04X}h (drive fault): the drive stays in fault until a reset")

    def _recover(self) -> None:
        """After an EMCY: a fault reset and homing again (on the clock's thread, never the CAN
        thread, whose SDO answers it waits for)."""
        self.recover = False
        try:
            self._fault_reset()
            self._start_homing(after_fault=True)
        except CommandError as exc:
            with self.lock:
                self.error = f"{self.error}; recovery failed: {exc}"

    def _heartbeat(self, state: int) -> None:
        """A heartbeat (on the CAN thread). Once the drive has beaten operational, one in another
        NMT state is a drive that rebooted or was stopped: it takes no PDO, so it is lost."""
        self.heartbeat_at = self.clock.now()
        if state == NMT_OPERATIONAL:
            self.beat_operational = True
        elif self.beat_operational:
            self.left_operational = state  # the watch ends the driver: not on this thread, which SDO answers need

    def _watch(self) -> None:
        """The heartbeat consumer, on the driver's clock every WATCH_S of real time. A stretch in
        which this process did not run (the watch woke STARVED_S late) does not count: a
        simulated drive in it did not run either, and a real one's heartbeats wait in the bus's
        queue."""
        woke = resumed = self.clock.now()
        while not self.lost:
            time.sleep(WATCH_S)
            if self.lost:
                return
            now = self.clock.now()
            if now - woke > STARVED_S:
                resumed = now
            woke = now
            self._check_heartbeat(now - max(self.heartbeat_at, resumed))

    def _check_heartbeat(self, silent_s: float) -> None:
        """None for HEARTBEAT_TIMEOUT_S (``silent_s`` since the last), or one out of NMT
        operational, and the drive is lost."""
        if silent_s > HEARTBEAT_TIMEOUT_S:
            self._lose(f"no heartbeat from the drive (node {self.node.id}) for {HEARTBEAT_TIMEOUT_S} s")
        elif self.left_operational is not None:
            state = self.left_operational
            self._lose(f"the drive (node {self.node.id}) left NMT operational (heartbeat state {state})")

    def _lose(self, why: str) -> None:
        """The drive is gone: quick stop (if it hears), the motion fails, the driver ends."""
        with self.lock:
            self.lost = True
        try:
            self._control(cia402.QUICK_STOP_COMMAND)
        except can.CanError:
            pass  # nobody to hear it
        self._fail(why)
        self.endpoint.publish("state", {**self.state(), "error": why})
        self.endpoint.flush()
        self.endpoint.close()  # its liveliness goes: the run stops, naming the bender

    # -- state ----------------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        with self.lock:
            try:
                drive = self._state().title
            except ValueError:
                drive = f"unknown (statusword {self.statusword:04X}h)"
            return {
                "t": round(self.clock.now(), 6),
                "drive": drive,
                "statusword": self.statusword,
                "angle_deg": self.counts / COUNTS_PER_DEG,
                "torque_permille": self.torque,
                "peak_torque_permille": self.peak_torque,
                "homed": self.homed,
                "moving": self.motion is not None,
                "motion": self.motion["id"] if self.motion is not None else self.last_id,
                "done": self.done,
                "failed": self.failed,
                "error": self.error,
                "fault": f"{self.fault_code:04X}h" if self.fault_code is not None else None,
                "answering": self.answering,
                "can": self.controller.state(),
            }

    def _tick(self, dt: float) -> None:
        if self.lost:
            return
        try:
            if self.lockstep and self.answering:  # a barrier: the answer comes after every frame sent before it
                self._sdo(0x6041)
                self._check_motion()
            if self.lockstep:
                self._check_heartbeat(self.clock.now() - self.heartbeat_at)
                if self.lost:
                    return
            if self.recover:
                self._recover()
        except CommandError:  # the heartbeat watch decides whether the drive is gone
            with self.lock:
                self.answering = False
        self.endpoint.publish("state", self.state())

    def close(self) -> None:
        self.lost = True
        self.endpoint.close()
        self.network.disconnect()
        if self.logger is not None:
            self.logger.stop()


class ErrorCounter(can.Listener):
    """The bus's health as a CAN controller counts it (ISO 11898-1's receive error counter): an
    error frame adds 8, a good frame takes 1 off; at 128 or more the controller is error-passive,
    below it error-active again."""

    PASSIVE = 128

    def __init__(self):
        self.count = 0

    def on_message_received(self, message) -> None:
        self.count = min(self.count + 8, 255) if message.is_error_frame else max(self.count - 1, 0)

    def state(self) -> str:
        return "error-passive" if self.count >= self.PASSIVE else "error-active"
