"""Fault files: checked at load with their places, and injected faults that fire and are journaled."""

import io
import json
import re
import time
import typing
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import zenoh
from support import Lockstep, eventually, tree_text

from shokunin.bus import BusClient, BusError, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.cli import main
from shokunin.drivers.host import DriverHost
from shokunin.drivers.world import TrueWorld
from shokunin.faults import FaultEntry, FaultKind, load_faults
from shokunin.runtime.errors import DeviceFault, LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.motion.robot import Robot

MOVE = "MoveJoints: {goal: [0.4, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}"


def faults_file(tmp_path, text):
    path = tmp_path / "faults.yaml"
    path.write_text(text)
    return path


def run_with(tmp_path, root, faults_text):
    tree = tmp_path / "t.yaml"
    tree.write_text(tree_text(root))
    log = tmp_path / "j.jsonl"
    spec = load_tree(tree)
    cell = Cell.for_tree(spec, faults=load_faults(faults_file(tmp_path, faults_text)))
    result = run_tree(spec, journal_path=str(log), resources=cell, stream=io.StringIO())
    return result, [json.loads(line) for line in Path(log).read_text().splitlines()]


def test_bad_fault_files_report_every_problem_with_its_place(tmp_path):
    path = faults_file(
        tmp_path,
        (
            "faults:\n"
            "  - {driver: amr, kind: crash, when: {after_s: 1}}\n"
            "  - {driver: arm, kind: explode, when: {count: 1}}\n"
            "  - {driver: bender, kind: jam, when: {count: 1}}\n"
            "  - {driver: arm, kind: stall, when: {soon: 1}}\n"
            "  - {driver: bus, kind: delay, when: {count: 0}}\n"
            "  - {driver: arm, kind: reject, when: {count: 1}, colour: red}\n"
        ),
    )
    with pytest.raises(LoadError) as info:
        load_faults(path)
    text = str(info.value)
    for expected in (
        ":2:14: faults[0]: unknown driver 'amr' (expected arm)",
        ":3:25: faults[1]: unknown kind 'explode' for arm (expected one of: crash, stall, reject)",
        ":4:28: faults[2]: unknown kind 'jam' for bender (expected one of: stall, can_timeout, can_error_frame, "
        "heartbeat_lost, wire_unseated)",
        ":5:38: faults[3]: 'when' needs one of: after_s, count, stroke",
        ":6:46: faults[4]: count must be a whole number of at least 1, got 0",
        ":6:5: faults[4]: bus delay needs 'seconds'",
        ":7:51: faults[5]: unknown option 'colour' for arm reject",
    ):
        assert expected in text, text
    assert main(["run", str(tmp_path / "none.yaml"), "--faults", str(path)]) == 2


def members(union):
    return typing.get_args(typing.get_args(union)[0])  # of an Annotated[Union[...], Field(discriminator=...)]


def test_every_kind_the_schema_accepts_is_a_fault_kind_and_is_journaled_as_its_name(tmp_path):
    accepted = [
        typing.get_args(model.model_fields["kind"].annotation)[0]
        for driver in members(FaultEntry)
        for model in members(driver)
    ]
    assert all(type(kind) is FaultKind for kind in accepted) and set(accepted) == set(FaultKind)
    (fault,) = load_faults(faults_file(tmp_path, "faults: [{driver: ft, kind: in_hand_slip, when: {count: 1}}]")).faults
    assert fault.kind is FaultKind.IN_HAND_SLIP
    assert json.dumps(fault.event()).startswith('{"kind": "in_hand_slip", ')


def test_a_rejected_move_fails_the_action_and_the_fault_is_journaled(tmp_path):
    result, events = run_with(tmp_path, MOVE, "faults:\n  - {driver: arm, kind: reject, when: {count: 1}}\n")
    assert result.status == "FAILURE"
    failure = next(e for e in events if e["event"] == "status" and e["status"] == "FAILURE")
    assert "protective stop" in failure["message"]
    fault = next(e for e in events if e["event"] == "fault")
    assert (fault["driver"], fault["kind"], fault["trigger"]) == ("arm", "reject", {"count": 1.0})


def test_a_crash_ends_the_run_with_exit_3_and_is_journaled(tmp_path):
    # (a driver process killed in mid-motion: tests/drivers/test_arm.py)
    result, events = run_with(tmp_path, MOVE, "faults:\n  - {driver: arm, kind: crash, when: {count: 1}}\n")
    assert result.exit_code == 3 and "driver lost: arm" in result.message
    kinds = [e.get("kind") for e in events if e["event"] == "fault"]
    assert kinds == ["crash"]


@pytest.fixture()
def timing_cell(tmp_path):
    """A cell paced at real time and a client, with the cell's fault plan (its count of requests
    served): for the bus faults, which delay and drop replies in wall time."""
    opened = []

    def start(text):
        endpoint, plan = free_endpoint(), load_faults(faults_file(tmp_path, text))
        host = DriverHost([endpoint], faults=plan)
        client = BusClient(open_session(connect=[endpoint]))
        opened.append((host, client))
        assert client.wait_alive("arm", 5.0)
        client.host = host  # for what a test reads of the drivers
        return client, plan, endpoint

    yield start
    for host, client in opened:
        client.close()
        client.session.close()
        host.close()


@pytest.fixture()
def faulty_cell(timing_cell):
    """A cell with the faults of a fault file's text, and a client of it."""
    return lambda text: timing_cell(text)[0]


@pytest.fixture()
def stepped(tmp_path):
    """A cell in lockstep with the test (it waits on simulated time), with the faults of a fault
    file's text."""
    opened = []

    def start(text):
        opened.append(Lockstep(faults=load_faults(faults_file(tmp_path, text))))
        return opened[-1]

    yield start
    for cell in opened:
        cell.close()


def test_bus_drop_loses_one_reply_and_delay_slows_every_reply(faulty_cell):
    client = faulty_cell(
        "faults:\n  - {driver: bus, kind: drop, when: {count: 2}}\n"
        "  - {driver: bus, kind: delay, when: {count: 3}, seconds: 0.15, duration_s: 60}\n"
    )
    start = time.monotonic()
    client.request("arm", "stop")
    assert time.monotonic() - start < 0.1
    start = time.monotonic()
    client.request("arm", "stop", timeout_s=0.3)  # its reply lost, sent again (idempotent): the 3rd is answered
    assert time.monotonic() - start >= 0.15
    for _ in range(2):
        start = time.monotonic()
        client.request("arm", "stop")
        assert time.monotonic() - start >= 0.15


def test_a_move_whose_reply_is_lost_is_not_sent_again(stepped):
    cell = stepped("faults:\n  - {driver: bus, kind: drop, when: {count: 2}}\n")
    client = cell.client
    q = client.request("arm", "stop")["q"]
    before = client.state("arm")
    with pytest.raises(BusError, match="no reply within 0.3 s \\(not sent again"):
        client.request("arm", "move", {"times": [0.0, 0.5], "positions": [q, [q[0] + 0.2, *q[1:]]]}, timeout_s=0.3)
    cell.advance(0.1)
    assert client.state("arm").message["trajectory"] == before.message["trajectory"]  # it never reached the arm


def test_an_idempotent_command_without_any_reply_is_a_device_fault(faulty_cell):
    client = faulty_cell(
        "".join(f"  - {{driver: bus, kind: drop, when: {{count: {n}}}}}\n" for n in (1, 2, 3)).join(["faults:\n", ""])
    )
    with pytest.raises(DeviceFault, match="arm: stop: no reply to 3 requests of 0.2 s"):
        client.request("arm", "stop", timeout_s=0.2)
    client.request("arm", "stop")  # the 4th is answered


@pytest.mark.parametrize("when", ["{count: 1}", "{after_s: 0.3}"])  # on the move itself, or during it
def test_a_lost_driver_ends_the_run_and_no_fallback_tries_around_it(tmp_path, when):
    root = f"""
    Fallback:
      children:
        - {MOVE}
        - Log: {{message: went on without the arm}}
    """
    result, events = run_with(tmp_path, root, f"faults:\n  - {{driver: arm, kind: crash, when: {when}}}\n")
    assert result.exit_code == 3 and "arm" in result.message  # "driver lost: arm", or gone before it was seen
    assert [e for e in events if e["event"] == "log"] == []
    assert [e["node"] for e in events if e.get("status") == "FAILURE"] == []  # a lost device is not a failed task


def test_a_stall_freezes_the_motion_for_its_duration_in_simulated_time(stepped):
    cell = stepped("faults:\n  - {driver: arm, kind: stall, when: {count: 1}, duration_s: 0.6}\n")
    client = cell.client
    home = client.state("arm").message["q"]
    reply = client.request("arm", "move", {"times": [0.0, 0.5], "positions": [home, [home[0] + 0.2, *home[1:]]]})
    started = client.state("arm").message["t"]
    assert cell.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], simulated_s=3.0)
    took = client.state("arm").message["t"] - started
    assert took == pytest.approx(0.5 + 0.6, abs=0.05)  # simulated seconds: the plan plus the stall


def test_faults_due_together_all_apply_and_a_timed_reject_waits_for_the_next_move(stepped):
    cell = stepped("faults:\n  - {driver: arm, kind: reject, when: {after_s: 0.1}}\n")
    client = cell.client
    cell.advance(0.3)  # past the reject's instant, with no move to refuse yet
    with pytest.raises(BusError, match="sim/arm/move: refused: protective stop"):
        client.request("arm", "move", {"times": [0, 1], "positions": [[0.0] * 6, [0.0] * 6]})


def test_a_crash_and_a_reject_on_the_same_move_both_happen(stepped):
    cell = stepped(
        "faults:\n  - {driver: arm, kind: reject, when: {count: 1}}\n  - {driver: arm, kind: crash, when: {count: 1}}\n"
    )
    client = cell.client
    fired = []
    client.on_fault(lambda device, message: fired.append(message["kind"]))  # the drivers hear it (Lockstep)
    with pytest.raises(DeviceFault, match="refused: the arm crashed"):  # it answered as it went
        client.request("arm", "move", {"times": [0, 1], "positions": [[0.0] * 6, [0.0] * 6]})
    assert eventually(lambda: not client.alive("arm"))  # its liveliness goes, in the bus's time
    assert eventually(lambda: len(fired) >= 2)  # both reports, which the bus delivers in its time
    assert sorted(fired) == ["crash", "reject"]


def test_bus_faults_count_the_requests_of_every_driver(faulty_cell):
    client = faulty_cell("faults:\n  - {driver: bus, kind: drop, when: {count: 2}}\n")
    assert client.wait_alive("gripper", 5.0)
    client.request("arm", "stop")
    with pytest.raises(BusError, match="sim/gripper/open: no reply"):
        client.request("gripper", "open", timeout_s=0.3)


@pytest.mark.parametrize(
    "entry,expected",
    [
        ("{driver: [arm], kind: crash, when: {count: 1}}", "'driver' and 'kind' are names, got ['arm']"),
        ("{driver: arm, kind: crash, when: {count: 2.5}}", "count must be a whole number of at least 1, got 2.5"),
        ("{driver: ft, kind: blocked, when: {stroke: 1}}", "'point' goes with 'stroke'"),
        ("{driver: arm, kind: crash, when: {capture: 1}}", "'when' needs one of: after_s, count, stroke"),
        ("{driver: scene, kind: surface_offset, when: {count: 1}}", "'when' needs one of: stroke"),
        ("{driver: scene, kind: pen_offset, when: {stroke: 0, point: 1}}", "pen_offset takes no 'when'"),
        (
            "{driver: scene, kind: pen_offset, translation: [0, 1]}",
            "'translation' must be a list of 3 numbers, got [0, 1]",
        ),
        (
            "{driver: ft, kind: in_hand_slip, when: {count: 1}, angle_deg: -5, torque_nm: -1}",
            "'torque_nm' must be a number >= 0, got -1",
        ),
        (
            "{driver: camera, kind: occlusion, when: {capture: 0}}",
            "capture must be a whole number of at least 1, got 0",
        ),
    ],
)
def test_malformed_fault_entries_are_located_errors(tmp_path, entry, expected):
    with pytest.raises(LoadError, match=re.escape(expected)):
        load_faults(faults_file(tmp_path, f"faults:\n  - {entry}\n"))


def test_a_fault_at_a_workflow_position_fires_when_force_mode_reaches_that_point(stepped):
    cell = stepped("faults:\n  - {driver: arm, kind: crash, when: {stroke: 2, point: 3}}\n")
    client = cell.client
    robot = Robot("ur3")
    q = np.array(client.state("arm").message["q"])
    tcp = robot.fk(q)
    path = [(tcp.translation + [0.0, 0.005 * k, 0.0]).tolist() for k in range(8)]
    follow = {"positions": path, "orientation": tcp.rotation.tolist(), "speed": 0.05, "force": 0.0}
    reply = client.request("arm", "follow", {**follow, "stroke": 1})  # another stroke: nothing happens
    assert cell.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], simulated_s=3.0)
    assert client.alive("arm")
    back = robot.fk(np.array(client.state("arm").message["q"]))
    path = [(back.translation - [0.0, 0.005 * k, 0.0]).tolist() for k in range(8)]
    client.request("arm", "follow", {**follow, "positions": path, "stroke": 2, "first_point": 1})
    assert cell.wait_until(lambda: cell.host.arm.endpoint.withdrawn, simulated_s=2.0)  # it crashed on its way
    assert eventually(lambda: not client.alive("arm"))
    tip = robot.fk(np.array(client.state("arm").message["q"])).translation
    assert np.linalg.norm(tip - path[2]) < 0.003  # it crashed at point 3 of stroke 2: the path's third point


def test_scene_faults_make_the_true_world_differ_and_are_journaled_at_the_first_request(tmp_path):
    result, events = run_with(
        tmp_path,
        MOVE,
        (
            "faults:\n"
            "  - {driver: scene, kind: surface_offset, translation: [0, -0.004, 0], rpy: [0, 0, 10]}\n"
            "  - {driver: scene, kind: pen_offset, pen: red, translation: [0, 0, 0.01]}\n"
        ),
    )
    assert result.status == "SUCCESS"
    faults = [e for e in events if e["event"] == "fault"]
    assert [(f["driver"], f["kind"]) for f in faults] == [("scene", "surface_offset"), ("scene", "pen_offset")]
    assert faults[0]["translation"] == [0, -0.004, 0] and faults[1]["pen"] == "red"


def test_scene_offsets_move_the_true_surface_and_the_grasped_pen(tmp_path):
    plan = load_faults(
        faults_file(
            tmp_path,
            (
                "faults:\n"
                "  - {driver: scene, kind: surface_offset, translation: [0, -0.004, 0], rpy: [0, 0, 10]}\n"
                "  - {driver: scene, kind: pen_offset, pen: red, translation: [0, 0, 0.01], rpy: [0, 0, 5]}\n"
            ),
        )
    )
    scene = load_scene("cylinder")
    world = TrueWorld(scene, plan)
    planned, true = scene.surface.pose, world.surface.pose
    assert np.allclose(true.translation - planned.translation, [0, -0.004, 0])
    assert np.degrees(pin.rpy.matrixToRpy(planned.rotation.T @ true.rotation))[2] == pytest.approx(10.0)
    across = pin.SE3(
        pin.utils.rotate("y", np.pi / 2), np.array([-0.07, 0.0, 0.0])
    )  # tcp_T_pen of a grasp across the body
    for name, moved in (
        ("black", pin.SE3.Identity()),
        ("red", pin.SE3(pin.utils.rotate("z", np.radians(5)), np.array([0, 0, 0.01]))),
    ):
        tcp = scene.pen(name).pose * across.inverse()
        assert world.grasp(tcp, 0.05, 0.02)[0] == name
        assert world.in_hand.isApprox(across * moved, 1e-9)  # settled in the fingers off the planned pose by the fault
        world.release(tcp)


def test_an_offset_of_something_the_scene_lacks_is_a_load_error_naming_the_fault(tmp_path):
    path = faults_file(tmp_path, "faults:\n  - {driver: scene, kind: machine_offset, translation: [0.01, 0, 0]}\n")
    with pytest.raises(
        LoadError, match=r"faults.yaml:2:5: machine_offset: scene 'cylinder' has no object with role 'machine'"
    ):
        DriverHost([free_endpoint()], faults=load_faults(path))


def test_a_stop_that_times_out_is_sent_three_times_and_then_is_a_device_fault(timing_cell):
    client, _, _ = timing_cell("faults:\n  - {driver: bus, kind: delay, when: {count: 1}, seconds: 0.4}\n")
    sent = []
    client.tap(lambda where, message: sent.append(where))
    with pytest.raises(DeviceFault, match="arm: stop: no reply to 3 requests of 0.2 s"):
        client.request("arm", "stop", timeout_s=0.2)  # zenoh's own "Timeout" reply is no reply
    assert [where for where in sent if where.startswith("shokunin/sim/arm/stop")] == [
        "shokunin/sim/arm/stop",
        "shokunin/sim/arm/stop/reply",
    ] * 3  # sent again, as an idempotent command is, each time unanswered


def test_a_move_that_times_out_is_not_sent_again(timing_cell):
    client, plan, _ = timing_cell("faults:\n  - {driver: bus, kind: delay, when: {count: 1}, seconds: 0.4}\n")
    replied = []
    client.host.arm.endpoint.tap = lambda where, message: replied.append(where) if where.endswith("/reply") else None
    with pytest.raises(BusError, match=r"sim/arm/move: no reply within 0.2 s \(not sent again"):
        client.request("arm", "move", {"times": [0, 1], "positions": [[0.0] * 6, [0.0] * 6]}, timeout_s=0.2)
    assert eventually(lambda: replied)  # until the late one is served
    assert plan.bus_requests == 1 and replied == ["shokunin/sim/arm/move/reply"]


def test_a_dropped_request_is_left_unanswered_so_that_its_caller_times_out(timing_cell):
    _, _, endpoint = timing_cell("faults:\n  - {driver: bus, kind: drop, when: {count: 1}}\n")
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    with zenoh.open(config) as plain:
        (dropped,) = plain.get("shokunin/sim/arm/stop", payload="{}", timeout=0.3)
        assert dropped.ok is None and dropped.err.payload.to_string() == "Timeout"  # zenoh's, not the driver's
        (answered,) = plain.get("shokunin/sim/arm/stop", payload="{}", timeout=2.0)
        assert json.loads(answered.ok.payload.to_string())["ok"] is True


def test_a_run_whose_stop_gets_no_reply_ends_with_a_device_fault(tmp_path):
    result, _ = run_with(tmp_path, MOVE, "faults:\n  - {driver: bus, kind: delay, when: {count: 1}, seconds: 1.5}\n")
    assert result.exit_code == 3, result.message  # not a failed task: the arm cannot be stopped
    assert "arm: stop: no reply to 3 requests of 1 s" in result.message


def test_a_stall_holds_a_force_mode_path_for_its_duration_then_it_goes_on(stepped):
    cell = stepped("faults:\n  - {driver: arm, kind: stall, when: {stroke: 0, point: 2}, duration_s: 0.6}\n")
    client = cell.client
    fired = []
    client.on_fault(lambda device, message: fired.append(message))
    robot = Robot("ur3")
    tcp = robot.fk(np.array(client.state("arm").message["q"]))
    path = [(tcp.translation + [0.0, 0.005 * k, 0.0]).tolist() for k in range(8)]  # 35 mm: 0.7 s at 0.05 m/s
    follow = {"positions": path, "orientation": tcp.rotation.tolist(), "speed": 0.05, "force": 0.0}
    states = []  # every state the arm publishes: in lockstep, the latest at each instant the test wakes at
    subscriber = client.session.declare_subscriber(  # on the client's session, which the states reach already
        "shokunin/sim/arm/state", lambda sample: states.append(json.loads(sample.payload.to_string()))
    )
    reply = client.request("arm", "follow", {**follow, "compliant": False, "stroke": 0})
    assert cell.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], simulated_s=3.0)
    assert eventually(lambda: states and states[-1]["done"] >= reply["trajectory"])  # the same bus, another subscriber
    subscriber.undeclare()
    begun = next(s["t"] for s in states if s["trajectory"] == reply["trajectory"])
    took = next(s["t"] for s in states if s["done"] >= reply["trajectory"]) - begun
    assert [f["kind"] for f in fired] == ["stall"]
    assert took == pytest.approx(0.7 + 0.6, abs=0.05)  # simulated seconds: the path plus the stall
    at = fired[0]["at_s"]
    during = [robot.fk(np.array(s["q"])).translation for s in states if at + 0.02 < s["t"] < at + 0.58]
    assert len(during) > 10 and all(s["moving"] for s in states if at < s["t"] < at + 0.6)
    assert np.ptp(np.array(during), axis=0).max() < 1e-6  # reported moving, it stood still; then it went on
    tip = robot.fk(np.array(client.state("arm").message["q"])).translation
    assert np.linalg.norm(tip - path[-1]) < 1e-3
