"""The simulated bending-machine drive as a CANopen master sees it, over python-can's virtual bus:
the CiA 402 state machine through the standard's transitions, profile position moves by RPDO,
homing on the photo-interrupter, a stall's following error (EMCY, Fault, fault reset), the
heartbeat, and writes the drive refuses."""

import math
import uuid

import canopen
import pytest

from shokunin.drivers import cia402
from shokunin.drivers.canbus import CanLink
from shokunin.drivers.cia402 import State
from shokunin.drivers.stepper_drive import EDS, SimDrive

DT = 0.002  # s: the cell's step


@pytest.fixture
def bus():
    """A drive and a master (canopen's RemoteNode from the same EDS) on a virtual bus of their own."""
    link = CanLink("virtual", f"drive-{uuid.uuid4().hex}")
    drive = SimDrive(link, angle=math.radians(-30.0))
    network = canopen.Network().connect(**link.options(), receive_own_messages=False)
    node = network.add_node(link.node, str(EDS))
    node.sdo.RESPONSE_TIMEOUT = 5.0  # a loaded machine's threads may be slow; nothing here waits on it otherwise
    yield drive, node
    network.disconnect()
    drive.close()


def state(node) -> State:
    return cia402.state_of(node.sdo[0x6041].raw)


def run(drive, until, limit_s=30.0):
    """Step the drive until ``until()`` holds (simulated time; at most ``limit_s``); the seconds it took."""
    for count in range(int(limit_s / DT)):
        if until():
            return count * DT
        drive.step(DT)
    raise AssertionError(f"not reached in {limit_s} s of the drive's time")


def enable(node):
    for word in (cia402.SHUTDOWN, cia402.SWITCH_ON_COMMAND, cia402.ENABLE):
        node.sdo[0x6040].raw = word
    assert state(node) == State.OPERATION_ENABLED


def moving_to_90_degrees(drive, node):
    """A profile position move to 90° by SDO, stepped until the roller is 10° along."""
    node.sdo[0x6060].raw = cia402.PROFILE_POSITION
    enable(node)
    node.sdo[0x607A].raw = 9000
    node.sdo[0x6040].raw = cia402.ENABLE | cia402.NEW_SETPOINT
    run(drive, lambda: node.sdo[0x6064].raw > 1000)


def test_the_state_machine_takes_every_commanded_transition_of_the_standard(bus):
    drive, node = bus
    assert state(node) == State.SWITCH_ON_DISABLED  # 0 and 1 at power-on
    steps = [  # controlword, state after, the standard's transition
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.SWITCH_ON_COMMAND, State.SWITCHED_ON, 3),
        (cia402.ENABLE, State.OPERATION_ENABLED, 4),
        (cia402.DISABLE_OPERATION, State.SWITCHED_ON, 5),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 6),
        (cia402.QUICK_STOP_COMMAND, State.SWITCH_ON_DISABLED, 7),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 7),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.ENABLE, State.OPERATION_ENABLED, 3),  # 3 and 4 at once
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 8),
        (cia402.ENABLE, State.OPERATION_ENABLED, 3),
        (cia402.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 9),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.SWITCH_ON_COMMAND, State.SWITCHED_ON, 3),
        (cia402.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 10),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.SWITCH_ON_COMMAND, State.SWITCHED_ON, 3),
        (cia402.QUICK_STOP_COMMAND, State.SWITCH_ON_DISABLED, 10),
        (cia402.SHUTDOWN, State.READY_TO_SWITCH_ON, 2),
        (cia402.ENABLE, State.OPERATION_ENABLED, 3),
        (cia402.QUICK_STOP_COMMAND, State.QUICK_STOP_ACTIVE, 11),
        (cia402.ENABLE, State.OPERATION_ENABLED, 16),
        (cia402.QUICK_STOP_COMMAND, State.QUICK_STOP_ACTIVE, 11),
        (cia402.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED, 12),
    ]
    for word, after, number in steps:
        before = state(node)
        assert cia402.TRANSITIONS[(before, cia402.command(word))] == (after, number)
        node.sdo[0x6040].raw = word
        assert state(node) == after, f"transition {number} from {before.title}"
    for word in (cia402.SWITCH_ON_COMMAND, cia402.ENABLE):  # not from switch on disabled
        node.sdo[0x6040].raw = word
        assert state(node) == State.SWITCH_ON_DISABLED
    assert node.sdo[0x6041].raw & cia402.REMOTE


def test_a_profile_position_move_by_rpdo_is_a_trapezoid_and_reports_its_target_by_tpdo(bus):
    drive, node = bus
    node.nmt.state = "OPERATIONAL"
    node.tpdo.read()
    node.rpdo.read()
    node.sdo[0x6060].raw = cia402.PROFILE_POSITION
    enable(node)
    speed, acceleration = node.sdo[0x6081].raw, node.sdo[0x6083].raw  # counts/s, counts/s²
    rpdo = node.rpdo[1]
    rpdo["Target position"].raw = 9000  # 90°
    rpdo["Controlword"].raw = cia402.ENABLE | cia402.NEW_SETPOINT
    rpdo.transmit()
    assert node.sdo[0x6041].raw & cia402.SETPOINT_ACKNOWLEDGE  # answered after the RPDO was taken
    peak = []
    took = run(drive, lambda: peak.append(abs(drive.velocity)) or drive.at_target())
    expected = 9000 / speed + speed / acceleration  # cruise, plus the ramps' lost time
    assert took == pytest.approx(expected, abs=0.01) and max(peak) == pytest.approx(speed)
    assert node.sdo[0x6064].raw == 9000 and math.degrees(drive.angle) == pytest.approx(60.0)  # from -30°
    tpdo = node.tpdo[1]
    drive.step(DT)
    tpdo.wait_for_reception(timeout=5.0)
    assert tpdo["Position actual value"].raw == 9000 and tpdo["Statusword"].raw & cia402.TARGET_REACHED


def test_the_torque_actual_value_is_the_load_through_the_gearbox_and_its_friction_while_turning(bus):
    drive, node = bus
    node.nmt.state = "OPERATIONAL"
    node.tpdo.read()
    rated = node.sdo[0x6076].raw / 1000.0  # N·m at the motor
    assert node.sdo[0x6077].raw == 0  # standing, unloaded
    moving_to_90_degrees(drive, node)
    idle = node.sdo[0x6077].raw
    assert 0 < idle < 10  # turning free: the gearbox's friction alone, a few ‰
    drive.load = 1.42  # N·m at the roller: a 2.9 mm steel wire's plastic moment
    drive.step(DT)
    assert node.sdo[0x6077].raw == pytest.approx(idle + 1000 * 1.42 / 10 / rated, abs=1)
    tpdo = node.tpdo[1]
    drive.step(0.02)  # past the event timer
    tpdo.wait_for_reception(timeout=5.0)
    assert tpdo["Torque actual value"].raw == node.sdo[0x6077].raw  # in TPDO1 beside the status and position


def test_a_quick_stop_brakes_on_its_ramp_then_disables(bus):
    drive, node = bus
    node.sdo[0x6060].raw = cia402.PROFILE_POSITION
    enable(node)
    node.sdo[0x607A].raw = 9000
    node.sdo[0x6040].raw = cia402.ENABLE | cia402.NEW_SETPOINT
    run(drive, lambda: abs(drive.velocity) == node.sdo[0x6081].raw)
    node.sdo[0x6040].raw = cia402.QUICK_STOP_COMMAND
    assert state(node) == State.QUICK_STOP_ACTIVE
    speed, braking = abs(drive.velocity), node.sdo[0x6085].raw
    took = run(drive, lambda: state(node) == State.SWITCH_ON_DISABLED)  # option code 2
    assert took == pytest.approx(speed / braking, abs=2 * DT) and node.sdo[0x6064].raw < 9000


@pytest.mark.parametrize("start_deg", [-30.0, 20.0])
def test_homing_finds_the_photo_interrupters_edge_from_either_side(bus, start_deg):
    drive, node = bus
    drive.angle = drive.origin = math.radians(start_deg)
    node.sdo[0x6060].raw = cia402.HOMING
    node.sdo[0x6098].raw = 19
    enable(node)
    node.sdo[0x6040].raw = cia402.ENABLE | cia402.NEW_SETPOINT
    assert not node.sdo[0x6041].raw & cia402.TARGET_REACHED  # under way
    run(drive, lambda: node.sdo[0x6041].raw & cia402.HOMING_ATTAINED)
    word = node.sdo[0x6041].raw
    assert word & cia402.TARGET_REACHED and not word & cia402.HOMING_ERROR
    assert node.sdo[0x6064].raw == 0 and abs(math.degrees(drive.angle)) < 0.01  # counted from the machine's zero


def test_a_stall_is_a_following_error_emcy_and_fault_until_reset(bus):
    drive, node = bus
    moving_to_90_degrees(drive, node)
    drive.block()
    run(drive, lambda: state(node) == State.FAULT)  # its answer came after the EMCY, in order
    (emcy,) = node.emcy.active
    assert emcy.code == 0x8611 and emcy.register and node.sdo[0x6041].raw & cia402.FOLLOWING_ERROR
    assert node.sdo[0x1003][1].raw == 0x8611 and node.sdo[0x1001].raw and node.sdo[0x603F].raw == 0x8611
    stopped = node.sdo[0x6064].raw
    for _ in range(100):
        drive.step(DT)
    assert node.sdo[0x6064].raw == stopped  # in fault nothing moves
    node.sdo[0x6040].raw = cia402.ENABLE | cia402.FAULT_RESET  # the bit's rising edge
    assert state(node) == State.SWITCH_ON_DISABLED and node.sdo[0x1001].raw == 0
    node.sdo[0x1003][0].raw = 0
    assert node.sdo[0x1003][0].raw == 0


def test_the_heartbeat_beats_on_the_drives_clock_and_stops_when_its_time_is_0(bus):
    drive, node = bus
    beats = []
    node.network.subscribe(0x700 + node.id, lambda can_id, data, timestamp: beats.append(data[0]))
    node.sdo[0x1017].raw = 50
    counted = []
    for period_ms in (50, 0):
        node.sdo[0x1017].raw = period_ms
        assert node.sdo[0x1017].raw == period_ms  # its answer comes after every frame sent before it
        beats.clear()
        for _ in range(round(1.0 / DT)):  # a second of the drive's clock
            drive.step(DT)
        assert node.sdo[0x1017].raw == period_ms
        counted.append(len(beats))
    assert counted == [20, 0] and set(beats) <= {127}  # pre-operational (NMT state 127)


def test_a_mode_or_homing_method_the_drive_lacks_is_refused(bus):
    drive, node = bus
    for index, value in ((0x6060, 3), (0x6098, 1)):  # profile velocity; homing on a limit switch
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[index].raw = value
        assert refused.value.code == 0x06090030
    assert node.sdo[0x6060].raw == 0 and node.sdo[0x6098].raw == 19  # unchanged


def test_steps_lost_within_the_following_window_leave_the_target_unreached(bus):
    drive, node = bus
    moving_to_90_degrees(drive, node)
    drive.block()
    for _ in range(25):  # 50 ms at 30°/s: 1.5° lost, inside the 2° following error window
        drive.step(DT)
    drive.block(False)
    run(drive, lambda: drive.velocity == 0.0 and drive.demand == 9000)
    word, position = node.sdo[0x6041].raw, node.sdo[0x6064].raw
    assert state(node) == State.OPERATION_ENABLED and not word & cia402.FOLLOWING_ERROR
    assert 9000 - position == pytest.approx(150, abs=3) and not word & cia402.TARGET_REACHED  # beyond 6067h


def test_tpdo1_goes_every_event_timer_period_and_only_on_change_with_the_timer_off(bus):
    drive, node = bus
    frames = []
    node.network.subscribe(0x180 + node.id, lambda can_id, data, timestamp: frames.append(bytes(data)))
    node.nmt.state = "OPERATIONAL"
    run(drive, lambda: len(frames) > 0)
    counted = {}
    for timer_ms in (10, 0):
        node.sdo[0x1800][5].raw = timer_ms
        frames.clear()
        for _ in range(round(1.0 / DT)):  # a second of the drive standing still
            drive.step(DT)
        assert node.sdo[0x1800][5].raw == timer_ms  # its answer comes after every frame the drive sent before it
        counted[timer_ms] = len(frames)
    assert counted[10] == pytest.approx(100, abs=2) and counted[0] == 0
