"""The bending machine's stepper drive, simulated: a CANopen device (CiA 301: NMT, an SDO server,
one RPDO and one TPDO, heartbeat, EMCY) with the CiA 402 drive profile (its state machine,
profile position and homing modes) on a python-can bus, turning the bending roller.

Its object dictionary is the shipped EDS (``shokunin/data/bender_drive.eds``; docs/bender.md):
positions count 0.01° of the bending roller, velocities 0.01°/s, accelerations 0.01°/s². The
master writes the controlword and the target position in RPDO1 (``0x200`` + node) or by SDO; the
drive sends its statusword and position in TPDO1 (``0x180`` + node) when they change (at most
once an inhibit time, 1800h:3, 5 ms) and every event-timer period (1800h:5, 10 ms), PDOs only
while NMT operational, and its heartbeat every 1017h ms of its own clock.

Motion happens in :meth:`SimDrive.step`, on the cell's simulated clock: a trapezoidal profile to
the target at 6081h/6083h/6084h, the roller following the demand unless it is blocked (a stall:
the steps lost stay lost, and a lag past the following error window, 6065h, is EMCY 8611h,
fault reaction, Fault).
Its torque actual value (6077h, ‰ of the motor's rated torque 6076h, in TPDO1 too) is the load
the cell puts on the roller (:attr:`SimDrive.load`: the wire the roller wraps) through the 1:10
gearbox, plus the gearbox's own friction while it turns: a press that wraps no wire reads only that.
Homing (method 19) finds the photo-interrupter's edge at the machine's zero and counts positions
from there; methods 35 and 37 take the position where the roller stands.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shokunin import lazy
from shokunin.drivers import cia402
from shokunin.drivers.canbus import NOTIFIER_CYCLE_S, CanLink
from shokunin.drivers.cia402 import State
from shokunin.faults import FaultKind

can = lazy.load("can")
canopen = lazy.load("canopen")

EDS = Path(__file__).resolve().parent.parent / "data" / "bender_drive.eds"
UNIT = math.radians(0.01)  # rad: one count of position (0.01° of the bending roller)
SEARCH, HERE = (19,), (35, 37)  # 6098h: to the photo-interrupter (home switch, positive), or the position now
HOMING_TRAVEL = math.radians(400.0)  # rad: a search that finds no edge in this much travel is a homing error
EMCY_FOLLOWING_ERROR = 0x8611  # CiA 402: following error
ERROR_REGISTER_GENERIC, ERROR_REGISTER_MANUFACTURER = 0x01, 0x80
SDO_VALUE_RANGE = 0x06090030  # SDO abort: value range of parameter exceeded
GEAR_RATIO = 10.0  # the stepper turns the roller through a 1:10 gearbox (docs/reference.md)
FRICTION_NM = 0.02  # N·m at the motor: the gearbox's friction while the roller turns


class SimDrive:
    """The simulated drive at ``link`` (its CAN bus and node id; python-can's ``virtual``
    interface: the process's in-memory bus). The roller stands at ``angle`` (rad,
    from the machine's true zero, where the photo-interrupter's edge is) at power-on, where the
    drive counts position 0; :meth:`step` moves it."""

    def __init__(
        self,
        link: CanLink,
        angle: float = 0.0,
        faults=None,
        report: Callable[[Any], None] | None = None,
    ):
        self.lock = threading.RLock()
        self.faults = faults  # the FaultPlan whose bender faults fire here
        self.report = report  # told of each fault that fires (the cell journals it)
        self.elapsed = 0.0  # s: simulated time since power-on
        self.setpoints = 0  # set-points taken: the faults' count
        self.blocked_until: float | None = None  # s: a stall's end
        self.angle = angle  # rad: the roller's true angle
        self.load = 0.0  # N·m: what the cell resists the roller's turning with (the wire it wraps)
        self.origin = angle  # rad: the true angle at which the drive counts 0
        self.demand = 0.0  # counts: the profile's position now (6062h)
        self.velocity = 0.0  # counts/s: the profile's velocity now
        self.target = 0.0  # counts: where the profile goes
        self.state = State.SWITCH_ON_DISABLED  # transitions 0 and 1 happen at power-on
        self.controlword = 0
        self.setpoint_taken = False  # statusword bit 12 in profile position
        self.homing: dict | None = None  # the search under way: covered at its start, edge crossed, travel
        self.homed = False  # statusword bit 12 in homing: attained
        self.homing_failed = False  # statusword bit 13 in homing
        self.lagging = False  # statusword bit 13 in profile position: the following error
        self.blocked = False  # the roller cannot turn (a stall)
        self.lost_steps = 0.0  # counts the demand ran ahead of the roller while it was blocked
        self.errors: list[int] = []  # 1003h: the latest error code first
        self.sent_status: tuple[int, int, int] | None = None  # what TPDO1 sent last, and
        self.since_sent = 0.0  # s: how long ago
        self.deaf_until: float | None = None  # s: a CAN timeout's end: nothing heard or sent on the bus till then
        self.garbled_until: float | None = None  # s: error frames on the bus till then
        self.network = _DriveNetwork(self)
        self.node = canopen.LocalNode(link.node, canopen.import_od(str(EDS), link.node))
        self.network.add_node(self.node)
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._written)
        self.node.rpdo.read(from_od=True)
        self.node.tpdo.read(from_od=True)
        self.network.connect(**link.options(), receive_own_messages=False)
        self.node.rpdo.subscribe()
        self.node.rpdo[1].add_callback(self._received)
        self.node.nmt.send_command(0x81)  # reset: the boot-up message
        self.node.nmt.send_command(0x80)  # pre-operational: the heartbeat starts (1017h)

    # -- what the master reads and writes -------------------------------------------------------

    def statusword(self) -> int:
        with self.lock:
            word = self.state.bits | cia402.REMOTE
            if self.state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED):
                word |= cia402.VOLTAGE_ENABLED | 0x20  # bit 5: not quick-stopping
            elif self.state == State.QUICK_STOP_ACTIVE:
                word |= cia402.VOLTAGE_ENABLED
            if self.mode == cia402.HOMING:
                word |= (cia402.HOMING_ATTAINED if self.homed else 0) | (
                    cia402.HOMING_ERROR if self.homing_failed else 0
                )
                word |= cia402.TARGET_REACHED if self.homing is None else 0
            else:
                word |= cia402.SETPOINT_ACKNOWLEDGE if self.setpoint_taken else 0
                word |= cia402.FOLLOWING_ERROR if self.lagging else 0
                word |= cia402.TARGET_REACHED if self.at_target() else 0
            return word

    def torque(self) -> int:
        """6077h: the motor's torque, ‰ of its rated torque (6076h): the load through the
        gearbox, and its friction while the roller turns."""
        with self.lock:
            motor = self.load / GEAR_RATIO + (FRICTION_NM if self.velocity else 0.0)
            return round(1000.0 * motor / (self._param(0x6076) / 1000.0))

    def position(self) -> int:
        """6064h: the roller's position, counts from where the drive counts 0."""
        with self.lock:
            return round((self.angle - self.origin) / UNIT)

    @property
    def mode(self) -> int:
        return self._param(0x6060)

    def at_target(self) -> bool:
        """Statusword bit 10: the profile at its end, and the roller within the position window
        (6067h) of the target (not, after steps lost in a stall)."""
        arrived = self.velocity == 0.0 and abs(self.target - self.demand) < 0.5
        return arrived and abs(self.position() - self.target) <= self._param(0x6067)

    def _param(self, index: int, subindex: int = 0) -> int:
        """A value of the object dictionary, as the master last wrote it (or its default)."""
        entry = self.node.object_dictionary[index]
        variable = entry if isinstance(entry, canopen.objectdictionary.ODVariable) else entry[subindex]
        stored = self.node.data_store.get(index, {}).get(subindex)
        return variable.decode_raw(stored) if stored is not None else variable.default

    def _read(self, index: int, subindex: int, od) -> int | None:
        """SDO uploads of what the drive computes; None for the stored values."""
        live = {
            0x6041: self.statusword,
            0x6064: self.position,
            0x6062: lambda: round(self.demand),
            0x6077: self.torque,
            0x6061: lambda: self.mode,
            0x1001: self.error_register,
            0x603F: lambda: self.errors[0] if self.errors else 0,
        }
        if index in live:
            return live[index]()
        if index == 0x1003:
            history = list(self.errors)
            return len(history) if subindex == 0 else (history[subindex - 1] if subindex <= len(history) else 0)
        return None

    def error_register(self) -> int:
        """1001h: generic and manufacturer-specific error bits while in fault."""
        with self.lock:
            faulted = self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)
            return ERROR_REGISTER_GENERIC | ERROR_REGISTER_MANUFACTURER if faulted else 0

    def _written(self, index: int, subindex: int, od, data: bytes) -> None:
        """SDO downloads (and RPDO1's objects): the controlword acts; a mode the drive does not
        have, or a homing method, is refused; writing 0 to 1003h:0 clears the error history."""
        value = od.decode_raw(data)
        if index == 0x6040:
            self.control(value)
        elif index == 0x6060 and value not in (0, cia402.PROFILE_POSITION, cia402.HOMING):
            raise canopen.SdoAbortedError(SDO_VALUE_RANGE)
        elif index == 0x6098 and value not in SEARCH + HERE:
            raise canopen.SdoAbortedError(SDO_VALUE_RANGE)
        elif index == 0x1003 and subindex == 0:
            if value != 0:
                raise canopen.SdoAbortedError(SDO_VALUE_RANGE)
            with self.lock:
                self.errors.clear()

    def _received(self, rpdo) -> None:
        """RPDO1, as if its objects were written by SDO: the target, then the controlword."""
        if self.node.nmt.state == "OPERATIONAL":
            self.node.set_data(0x607A, 0, rpdo["Target position"].get_data())
            self.node.set_data(0x6040, 0, rpdo["Controlword"].get_data())

    def control(self, word: int) -> None:
        """A controlword: the state machine's transition, then the mode's bit 4 (a new set-point,
        or homing's start)."""
        with self.lock:
            previous, self.controlword = self.controlword, word
            before = self.state
            self.state, number = cia402.transition(self.state, word, previous)
            if number == 11:  # quick stop: no homing goes on; the profile brakes in step
                self.homing = None
            elif number == 15 or (before == State.OPERATION_ENABLED and self.state != before):
                self._hold()  # a fault reset, or out of operation (5, 8, 9)
            if number == 15:
                self.lagging = False
            if self.state != State.OPERATION_ENABLED:
                return
            rising = word & cia402.NEW_SETPOINT and not previous & cia402.NEW_SETPOINT
            if self.mode == cia402.PROFILE_POSITION:
                if rising:
                    target = self._param(0x607A) + (round(self.demand) if word & cia402.RELATIVE else 0)
                    self.target = float(min(max(target, self._param(0x607D, 1)), self._param(0x607D, 2)))
                    self.setpoint_taken = True
                    self.setpoints += 1
                elif not word & cia402.NEW_SETPOINT:
                    self.setpoint_taken = False
            elif self.mode == cia402.HOMING and rising:
                self.homed = self.homing_failed = False
                if self._param(0x6098) in HERE:
                    self._zero_here()
                else:
                    self.homing = {"start": self.interrupter(), "crossed": False, "travel": 0.0}

    def _hold(self) -> None:
        """The profile ends where the roller is: no motion, no homing under way."""
        self.demand = self.target = float(self.position())
        self.velocity, self.homing, self.lost_steps = 0.0, None, 0.0

    # -- motion ---------------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """``dt`` s of the drive: the faults due, the profile, the roller following it, the
        following error check, homing, and TPDO1 when the status changed or the event timer ran
        out."""
        self.elapsed += dt
        self._inject()
        self.network.step(dt)
        with self.lock:
            if self.state == State.FAULT_REACTION_ACTIVE:  # the reaction: the motor is stopped
                self.state = State.FAULT
            elif self.state == State.QUICK_STOP_ACTIVE:
                self._brake(dt, self._param(0x6085))
                if self.velocity == 0.0 and self._param(0x605A) in (1, 2, 3):  # then switch on disabled
                    self.state = State.SWITCH_ON_DISABLED
            elif self.state == State.OPERATION_ENABLED:
                if self.homing is not None:
                    self._home(dt)
                elif self.mode == cia402.PROFILE_POSITION and self.controlword & cia402.HALT:
                    self._brake(dt, self._param(0x6084))
                elif self.mode == cia402.PROFILE_POSITION:
                    self._profile(dt)
            self._follow()
            status = (self.statusword(), self.position(), self.torque())
            self.since_sent += dt
            waited = self.since_sent + 1e-9  # steps summed to a period count as that period
            changed = status != self.sent_status and waited >= self._param(0x1800, 3) / 10_000.0  # inhibit
            timer = self._param(0x1800, 5) / 1000.0  # 0: no event timer
            due = timer > 0 and waited >= timer
        if self.node.nmt.state == "OPERATIONAL" and (changed or due) and not self.deaf():
            tpdo = self.node.tpdo[1]
            tpdo["Statusword"].raw, tpdo["Position actual value"].raw, tpdo["Torque actual value"].raw = status
            tpdo.transmit()
            self.sent_status, self.since_sent = status, 0.0

    def _brake(self, dt: float, deceleration: float) -> None:
        """One step of braking to a stop at ``deceleration`` (counts/s²)."""
        change = min(abs(self.velocity), max(float(deceleration), 1.0) * dt)
        self.velocity -= math.copysign(change, self.velocity)
        self.demand += self.velocity * dt
        if self.velocity == 0.0:
            self.target = self.demand

    def _profile(self, dt: float) -> None:
        """One step of a trapezoidal profile to the target: up to the profile velocity (6081h)
        at the acceleration (6083h), braking at the deceleration (6084h) to arrive."""
        speed, acceleration = float(self._param(0x6081)), float(self._param(0x6083))
        braking = max(float(self._param(0x6084)), 1.0)
        togo = self.target - self.demand
        if abs(togo) < 0.5 and abs(self.velocity) <= braking * dt:
            self.demand, self.velocity = self.target, 0.0
            return
        direction = math.copysign(1.0, togo)
        if self.velocity * direction < 0 or self.velocity**2 / (2.0 * braking) >= abs(togo):
            self.velocity -= math.copysign(min(braking * dt, abs(self.velocity)), self.velocity)  # turn, or arrive
        else:
            self.velocity = direction * min(abs(self.velocity) + acceleration * dt, speed)
        if self.velocity * direction > 0 and abs(self.velocity * dt) >= abs(togo):
            self.demand, self.velocity = self.target, 0.0
        else:
            self.demand += self.velocity * dt

    def _follow(self) -> None:
        """The roller follows the demand, less the steps lost while it was blocked (its encoder
        counts where it really is); a lag past 6065h is a following error."""
        if self.blocked:
            self.lost_steps = self.demand - (self.angle - self.origin) / UNIT
        else:
            self.angle = self.origin + (self.demand - self.lost_steps) * UNIT
        if abs(self.lost_steps) > self._param(0x6065) and self.state == State.OPERATION_ENABLED and not self.lagging:
            self.lagging = True
            self.fault(EMCY_FOLLOWING_ERROR)

    def fault(self, code: int) -> None:
        """A fault the drive detects: EMCY ``code``, fault reaction, then Fault (the next step)."""
        with self.lock:
            self.errors.insert(0, code)
            del self.errors[8:]
            self._hold()
            self.state = State.FAULT_REACTION_ACTIVE
            register = self.error_register()
        if not self.deaf():  # a drive cut off from the bus sends nothing, its EMCY neither
            self.node.emcy.send(code, register)

    # -- homing ---------------------------------------------------------------------------------

    def interrupter(self) -> bool:
        """The photo-interrupter: its vane covers it on the positive side of the machine's zero."""
        return self.angle >= 0.0

    def _home(self, dt: float) -> None:
        """Method 19: towards the interrupter's edge at the search speed (6099h:1), back across
        it at the zero speed (6099h:2), and count 0 where it changes again; a homing error
        after HOMING_TRAVEL without an edge."""
        homing, covered = self.homing, self.interrupter()
        if not homing["crossed"] and covered != homing["start"]:
            homing["crossed"] = True
        elif homing["crossed"] and covered == homing["start"]:
            self._zero_here()
            return
        towards = -1.0 if homing["start"] else 1.0  # covered: the edge lies on the negative side
        self.velocity = towards * self._param(0x6099, 1) if not homing["crossed"] else -towards * self._param(0x6099, 2)
        self.demand += self.velocity * dt
        homing["travel"] += abs(self.velocity * dt) * UNIT
        if homing["travel"] > HOMING_TRAVEL:
            self._hold()
            self.homing_failed = True

    def _zero_here(self) -> None:
        self.origin = self.angle
        self.demand = self.target = self.lost_steps = 0.0
        self.velocity, self.homing, self.homed = 0.0, None, True

    # -- faults and life ------------------------------------------------------------------------

    def block(self, blocked: bool = True) -> None:
        """The roller stalls (cannot turn) or turns again."""
        with self.lock:
            self.blocked = blocked

    def deaf(self) -> bool:
        """Whether a CAN timeout is in force: the drive answers no SDO, takes no PDO, sends none."""
        return self.deaf_until is not None and self.elapsed < self.deaf_until

    def _inject(self) -> None:
        """The fault plan's bender faults due now: ``stall`` blocks the roller for its
        ``duration_s``; ``can_timeout`` has the drive deaf and mute on the bus for its
        ``duration_s`` (the roller goes on with what it was doing); ``heartbeat_lost`` silences
        the heartbeat for good; ``can_error_frame`` puts an error frame on the bus every step for
        its ``duration_s`` (a loose connector, a noisy cable)."""
        if self.garbled_until is not None and self.elapsed < self.garbled_until:
            self.network.bus.send(can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False))
        if self.blocked_until is not None and self.elapsed >= self.blocked_until:
            self.block(False)
            self.blocked_until = None
        if self.faults is None:
            return
        for fault in self.faults.fire("bender", self.elapsed, self.setpoints):
            if fault.kind == FaultKind.STALL:
                self.block()
                self.blocked_until = self.elapsed + fault.params["duration_s"]
            elif fault.kind == FaultKind.CAN_TIMEOUT:
                self.deaf_until = self.elapsed + fault.params["duration_s"]
            elif fault.kind == FaultKind.CAN_ERROR_FRAME:
                self.garbled_until = self.elapsed + fault.params["duration_s"]
            elif fault.kind == FaultKind.HEARTBEAT_LOST:
                self.node.nmt.stop_heartbeat()
            if self.report is not None:
                self.report(fault)

    def close(self) -> None:
        self.node.nmt.stop_heartbeat()
        self.network.disconnect()


class _DriveNetwork(canopen.Network):
    """The drive's side of the bus: what arrives while it is deaf (a CAN timeout) is lost; its
    periodic frames (the heartbeat, 1017h) go on the drive's clock, not in wall time."""

    NOTIFIER_CYCLE = NOTIFIER_CYCLE_S

    def __init__(self, drive: SimDrive):
        super().__init__()
        self.drive = drive
        self.periodic: list[_Periodic] = []

    def notify(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self.drive.deaf():
            super().notify(can_id, data, timestamp)

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> _Periodic:
        task = _Periodic(can_id, bytes(data), period)
        self.periodic.append(task)
        return task

    def step(self, dt: float) -> None:
        """``dt`` s of the drive's clock: the periodic frames due."""
        for task in list(self.periodic):
            if task.stopped:
                self.periodic.remove(task)
            elif task.due(dt):
                self.send_message(task.can_id, task.data)


class _Periodic:
    """A frame sent every ``period`` s of the drive's clock: canopen's periodic task, whose
    ``update`` and ``stop`` it answers."""

    def __init__(self, can_id: int, data: bytes, period: float):
        self.can_id, self.data, self.period = can_id, data, period
        self.waited, self.stopped = period, False  # the first goes at once

    def due(self, dt: float) -> bool:
        self.waited += dt
        if self.waited + 1e-9 < self.period:
            return False
        self.waited = 0.0
        return True

    def update(self, data: bytes) -> None:
        self.data = bytes(data)

    def stop(self) -> None:
        self.stopped = True
