"""The bender driver on the bus, speaking CiA 402 over CAN to the simulated drive: a plain zenoh
client homes it and bends 90°; the tree's leaves home, bend and release it; a stall fails the
bend naming the EMCY and the driver homes the drive again; a lost heartbeat ends the run, exit 3;
bad bends move nothing."""

import io
import json
import time

import pytest
import zenoh

from shokunin.bus import free_endpoint
from shokunin.cell import Cell
from shokunin.drivers.host import DriverHost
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


def run_machine(tmp_path, leaves: str, faults: str = ""):
    (tmp_path / "tree.yaml").write_text(TREE % leaves)
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    spec = load_tree(tmp_path / "tree.yaml")
    log = tmp_path / "journal.jsonl"
    cell = Cell.for_tree(spec, faults=plan, rate=None)
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=120)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


def ended(events, node):
    """The simulated time ``node`` (a path's end) finished, and how."""
    (end,) = [
        e for e in events if e.get("node", "").endswith(node) and e["event"] == "status" and e["status"] != "RUNNING"
    ][:1]
    return end["t"], end["status"], end.get("message", "")


def test_a_plain_zenoh_client_homes_the_bender_and_bends_90_degrees():
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="bend", rate=4.0)
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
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

    def finished(motion):
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            if states and states[-1]["done"] >= motion:
                return states[-1]
            assert not states or states[-1]["failed"] < motion, states[-1]
            time.sleep(0.01)
        raise AssertionError("the motion did not finish")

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
            ({"angle_deg": 10.0, "speed_deg_s": 0}, "not in (0"),
        ):
            text = json.dumps(bad).replace("NaN", "NaN")
            (reply,) = foreign.get("shokunin/sim/bender/bend", payload=text, timeout=5.0)
            answer = json.loads(reply.ok.payload.to_string())
            assert answer["ok"] is False and why in answer["error"], answer
        time.sleep(0.2)
        assert states[-1]["angle_deg"] == 90.0  # nothing moved
    finally:
        subscriber.undeclare()
        foreign.close()
        host.close()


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
