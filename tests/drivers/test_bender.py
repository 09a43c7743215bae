"""The bender driver on the bus, speaking CiA 402 over CAN to the simulated drive: a plain zenoh
client homes it and bends 90°; the tree's leaves home, bend and release it; a stall fails the
bend naming the EMCY and the driver homes the drive again; a lost heartbeat ends the run, exit 3;
bad bends move nothing."""

import io
import json
import random
import subprocess
import sys

import can
import canopen
import pytest
import zenoh
from support import Lockstep, eventually

from shokunin.bus import BusClient, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.drivers import cia402
from shokunin.drivers.stepper_drive import EDS
from shokunin.faults import load_faults
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

TREE = """\
tree: bend_machine
params: {scene: bend}
root:
  Sequence:
    children:
%s
"""


def run_machine(tmp_path, leaves: str, faults: str = "", can_log: str | None = None):
    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "tree.yaml").write_text(TREE % leaves)
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    spec = load_tree(tmp_path / "tree.yaml")
    log = tmp_path / "journal.jsonl"
    cell = Cell.for_tree(spec, faults=plan, rate=None, can_log=can_log)
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=120)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


def ended(events, node):
    """The simulated time ``node`` (a path's end) finished, and how."""
    (end,) = [
        e for e in events if e.get("node", "").endswith(node) and e["event"] == "status" and e["status"] != "RUNNING"
    ][:1]
    return end["t"], end["status"], end.get("message", "")


def test_a_plain_zenoh_client_homes_the_bender_and_bends_90_degrees():
    lockstep = Lockstep(scene="bend")  # the test waits on simulated time, whatever the load
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([lockstep.endpoint]))
    foreign = zenoh.open(config)
    states = []
    subscriber = foreign.declare_subscriber(
        "shokunin/sim/bender/state", lambda sample: states.append(json.loads(sample.payload.to_string()))
    )

    def command(name, request):
        (reply,) = foreign.get(f"shokunin/sim/bender/{name}", payload=json.dumps(request), timeout=5.0)
        answer = json.loads(reply.ok.payload.to_string())
        assert answer["ok"] is True, answer
        return answer

    def over(motion):  # the motion done, or failed, as the states the plain client reads say
        state = lockstep.client.state("bender").message
        return state["done"] >= motion or state["failed"] >= motion

    def finished(motion):
        assert lockstep.wait_until(lambda: over(motion), simulated_s=60.0, step_s=0.01), "the motion did not finish"
        latest = lockstep.client.state("bender").message
        assert eventually(lambda: states and states[-1] == latest)  # the plain client's states: the same, in lockstep
        assert states[-1]["failed"] < motion, states[-1]
        return states[-1]

    try:
        homed = finished(command("home", {})["motion"])
        assert homed["homed"] and homed["drive"] == "operation enabled" and abs(homed["angle_deg"]) < 0.02
        began = homed["t"]
        bent = finished(command("bend", {"angle_deg": 90.0, "speed_deg_s": 45.0})["motion"])
        assert bent["angle_deg"] == 90.0 and not bent["moving"]
        assert bent["t"] - began == pytest.approx(2.0 + 45.0 / 300.0, abs=0.1)  # 90° at 45°/s, the ramps
        for bad, why in (
            ({"angle_deg": 400.0}, "beyond the roller's"),
            ({"angle_deg": float("nan")}, "not JSON"),
            ({"angle_deg": 10.0, "speed_deg_s": 0.001}, "is not in [1.0, 90.0]"),  # a day for 90°
        ):
            text = json.dumps(bad).replace("NaN", "NaN")
            (reply,) = foreign.get("shokunin/sim/bender/bend", payload=text, timeout=5.0)
            answer = json.loads(reply.ok.payload.to_string())
            assert answer["ok"] is False and why in answer["error"], answer
        lockstep.advance(0.8)
        assert eventually(lambda: states[-1] == lockstep.client.state("bender").message)
        assert states[-1]["angle_deg"] == 90.0  # nothing moved
    finally:
        subscriber.undeclare()
        foreign.close()
        lockstep.close()


def test_the_leaves_home_bend_and_release_in_the_machines_time(tmp_path):
    leaves = (
        "      - HomeBender\n"
        "      - Bend: {angle_deg: 90}\n"
        "      - ReleaseBender\n"
        "      - Bend: {angle_deg: -45, speed_deg_s: 60}\n"
    )
    result, events = run_machine(tmp_path, leaves)
    assert result.status == "SUCCESS", result.message
    homed, bent, released, back = (ended(events, n)[0] for n in ("HomeBender", "/Bend", "ReleaseBender", "Bend#2"))
    assert bent - homed == pytest.approx(3.0 + 0.1, abs=0.05)  # 90° at 30°/s, and the ramps
    assert released - bent == pytest.approx(bent - homed, abs=0.05)  # back to where it began
    assert back - released == pytest.approx(0.75 + 0.2, abs=0.05)


def test_a_stall_fails_the_bend_naming_the_emcy_and_the_driver_homes_the_drive_again(tmp_path):
    leaves = (
        "      - HomeBender\n"
        "      - Retry:\n"
        "          num_attempts: 2\n"
        "          child:\n"
        "            Fallback:\n"
        "              children:\n"
        "                - Bend: {angle_deg: 90}\n"
        "                - Sequence: {children: [Wait: {seconds: 1.0}, AlwaysFailure]}\n"
    )
    stall = "  - {driver: bender, kind: stall, when: {count: 1}, duration_s: 0.5}\n"
    result, events = run_machine(tmp_path, leaves, stall)
    assert result.status == "SUCCESS", result.message
    (fault,) = [e for e in events if e["event"] == "fault"]
    assert fault["driver"] == "bender" and fault["kind"] == "stall"
    failed, status, message = ended(events, "Fallback/Bend")
    assert status == "FAILURE" and "EMCY 8611h (following error: the roller stalled)" in message
    assert failed - fault["t"] < 0.2  # 2° of lag at the bend's start
    done, status, _ = ended([e for e in events if e["t"] > failed + 1.0], "Fallback/Bend")
    assert status == "SUCCESS" and done - failed == pytest.approx(1.0 + 3.1, abs=0.1)  # homed by the driver meanwhile


def test_a_lost_heartbeat_ends_the_run_naming_the_bender(tmp_path):
    result, events = run_machine(
        tmp_path,
        "      - HomeBender\n      - Bend: {angle_deg: 120}\n",
        "  - {driver: bender, kind: heartbeat_lost, when: {after_s: 1.0}}\n",
    )
    assert result.status == "FAULT" and result.exit_code == 3
    assert "driver lost: bender" in result.message and "Bend" in result.message


def test_the_drive_in_a_process_of_its_own_killed_mid_bend_ends_the_run_naming_the_bender(tmp_path):
    """drive-sim on python-can's UDP multicast bus, the drivers on it, the run connected to them;
    the drive's process killed while the roller turns: its heartbeat stops, exit 3."""
    channel = f"239.74.163.2:{random.randint(40000, 60000)}"
    can = ["--can-interface", "udp_multicast", "--can-channel", channel]
    endpoint = free_endpoint()
    cli = [sys.executable, "-m", "shokunin.cli"]
    drive = subprocess.Popen([*cli, "drive-sim", *can], stdout=subprocess.PIPE, text=True)
    drivers = watcher = None
    try:
        assert "drive serving node 5" in drive.stdout.readline()
        drivers = subprocess.Popen(
            [*cli, "drivers", "--listen", endpoint, "--scene", "bend", *can], stdout=subprocess.PIPE, text=True
        )
        assert "drivers serving" in drivers.stdout.readline()
        (tmp_path / "tree.yaml").write_text(TREE % "      - HomeBender\n      - Bend: {angle_deg: 120}\n")
        journal = tmp_path / "journal.jsonl"
        run = subprocess.Popen(
            [*cli, "run", str(tmp_path / "tree.yaml"), "--connect", endpoint, "--journal", str(journal)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        watcher = BusClient(open_session(connect=[endpoint]))
        bending = {"event": "status", "node": "Sequence/Bend", "status": "RUNNING"}
        assert eventually(
            lambda: any(
                bending.items() <= json.loads(line).items()
                for line in (journal.read_text().split("\n")[:-1] if journal.exists() else [])  # whole lines
            ),
            wall_s=60.0,
        ), "the bend never started"

        def turning():  # homed at 0°: the roller turning, 10° into the bend
            return (s := watcher.state("bender")) is not None and s.message["moving"] and s.message["angle_deg"] > 10

        assert eventually(turning, wall_s=60.0)
        drive.kill()
        output, _ = run.communicate(timeout=60)
        assert run.returncode == 3, output
        result = json.loads(journal.read_text().splitlines()[-1])
        assert result["status"] == "FAULT" and "driver lost: bender while Sequence/Bend ran" in result["message"]
    finally:
        if watcher is not None:
            watcher.close()
            watcher.session.close()
        for process in (drive, drivers):
            if process is not None and process.poll() is None:
                process.terminate()
                process.wait(10)


def test_a_bends_can_trace_decodes_against_the_eds(tmp_path):
    """Every frame of a home and a 90° bend, read back from the .asc log, is one of the drive's
    COB-IDs and decodes by the EDS; the bend is its mode and speed by SDO, the set-point in RPDO1
    (controlword bit 4 up, acknowledged, then down) and TPDO1's positions rising to the target."""
    log = tmp_path / "bend.asc"
    result, _ = run_machine(tmp_path, "      - HomeBender\n      - Bend: {angle_deg: 90}\n", can_log=str(log))
    assert result.status == "SUCCESS", result.message
    od = canopen.import_od(str(EDS), 5)
    frames, writes, rpdos, positions = 0, [], [], []
    for message in can.ASCReader(str(log)):
        frames += 1
        cob, data = message.arbitration_id, bytes(message.data)
        if cob == 0x605:  # SDO request: expedited download (write) or upload (read)
            index, subindex = int.from_bytes(data[1:3], "little"), data[3]
            entry = od[index] if isinstance(od[index], canopen.objectdictionary.ODVariable) else od[index][subindex]
            if data[0] & 0xE0 == 0x20:
                writes.append((index, entry.decode_raw(data[4 : 4 + len(entry) // 8])))
            else:
                assert data[0] == 0x40, f"SDO request {data.hex()}"
        elif cob == 0x585:
            assert data[0] in (0x60, 0x43, 0x47, 0x4B, 0x4F), f"SDO answer {data.hex()}"  # no abort
        elif cob == 0x205:
            rpdos.append((int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:6], "little", signed=True)))
        elif cob == 0x185:
            positions.append((int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:6], "little", signed=True)))
        else:
            assert (cob, len(data)) in ((0x000, 2), (0x705, 1)), f"frame {cob:03X} {data.hex()}"  # NMT, heartbeat
    assert frames > 100
    assert (0x6060, cia402.HOMING) in writes and (0x6098, 19) in writes and (0x1017, 50) in writes
    mode = writes.index((0x6060, cia402.PROFILE_POSITION))
    assert writes[mode + 1] == (0x6081, 3000)  # 30°/s
    assert rpdos[-2:] == [(cia402.ENABLE | cia402.NEW_SETPOINT, 9000), (cia402.ENABLE, 9000)]
    bend = [p for word, p in positions if word & cia402.SETPOINT_ACKNOWLEDGE or p > 0]
    assert bend == sorted(bend) and bend[-1] == 9000 and positions[-1][0] & cia402.TARGET_REACHED


def test_a_can_timeout_mid_bend_delays_it_and_one_at_a_command_fails_it_naming_the_drive(tmp_path):
    bend = "      - HomeBender\n      - Bend: {angle_deg: 90}\n"
    result, events = run_machine(tmp_path / "mid", bend, "  - {driver: bender, kind: can_timeout, when: {count: 1}}\n")
    assert result.status == "SUCCESS", result.message  # the roller went on; the drive answers again after 0.5 s
    (fault,) = [e for e in events if e["event"] == "fault"]
    assert fault["kind"] == "can_timeout" and fault["duration_s"] == 0.5
    homed, _, _ = ended(events, "HomeBender")
    done, _, _ = ended(events, "/Bend")
    assert done - homed == pytest.approx(3.1, abs=0.1)  # the motion's own time: its end seen when the drive speaks
    deaf = "  - {driver: bender, kind: can_timeout, when: {after_s: 0.5}, duration_s: 5.0}\n"
    later = "      - HomeBender\n      - Wait: {seconds: 1.0}\n      - Bend: {angle_deg: 90}\n"
    result, events = run_machine(tmp_path / "at", later, deaf)
    assert result.status == "FAILURE" and result.exit_code == 1
    _, status, message = ended(events, "/Bend")
    assert status == "FAILURE" and "the drive does not answer" in message


def test_error_frames_make_the_controller_error_passive_until_good_frames_follow(tmp_path):
    (tmp_path / "tree.yaml").write_text(TREE % "      - HomeBender\n      - Bend: {angle_deg: 90}\n")
    (tmp_path / "faults.yaml").write_text("faults:\n  - {driver: bender, kind: can_error_frame, when: {count: 1}}\n")
    spec = load_tree(tmp_path / "tree.yaml")
    cell = Cell.for_tree(spec, faults=load_faults(tmp_path / "faults.yaml"), rate=None)
    seen = []
    cell.bus.session.declare_subscriber(
        "shokunin/sim/bender/state", lambda sample: seen.append(json.loads(sample.payload.to_string())["can"])
    )
    result = run_tree(spec, stream=io.StringIO(), resources=cell, timeout_s=120)
    assert result.status == "SUCCESS", result.message  # the frames got through
    passive = seen.index("error-passive")
    assert "error-active" in seen[passive:] and seen[0] == seen[-1] == "error-active"


def test_a_drive_that_leaves_nmt_operational_is_lost():
    """A drive that reboots (or is stopped) takes no PDO: its heartbeat says so, and the driver
    leaves the bus."""
    lockstep = Lockstep(scene="bend")  # the test waits on simulated time, whatever the load
    host, client = lockstep.host, lockstep.client
    try:
        assert lockstep.wait_until(lambda: host.bender.beat_operational, simulated_s=10.0, step_s=0.01)
        host.drive.node.nmt.send_command(0x80)  # pre-operational, as after a reset
        assert lockstep.wait_until(lambda: host.bender.lost, simulated_s=5.0, step_s=0.01)  # its next heartbeat says so
        assert eventually(lambda: not client.alive("bender"))  # its liveliness is gone, in the bus's time
    finally:
        lockstep.close()
