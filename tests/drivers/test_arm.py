"""The simulated arm driver on the bus, and the MoveJoints action against it."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from py_trees.common import Status
from support import WALL_GUARD_S, Harness, Lockstep, eventually, tree_text

from shokunin.actions.motion import halt, wait_done
from shokunin.bus import BusClient, BusError, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.drivers.host import DriverHost
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

HOME = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]


@pytest.fixture()
def lockstep():
    """The drivers in lockstep with the test: it waits on simulated time, whatever the load."""
    cell = Lockstep()
    yield cell
    cell.close()


@pytest.fixture()
def paced():
    """The drivers served apart, paced at real time (``shokunin drivers``), a client of theirs,
    and when they started (wall clock)."""
    endpoint, born = free_endpoint(), time.monotonic()
    host = DriverHost([endpoint])
    client = BusClient(open_session(connect=[endpoint]))
    assert client.wait_alive("arm", 5.0)
    client.state("arm")
    assert eventually(lambda: client.state("arm") is not None)
    yield client, born
    client.close()
    client.session.close()
    host.close()


def test_state_is_published_at_250_hz_or_more(paced):
    client, born = paced
    first = client.state("arm").message["t"]
    assert eventually(lambda: client.state("arm").message["t"] >= first + 1.0)  # a simulated second on
    latest = client.state("arm").message
    assert latest["q"] == pytest.approx(HOME)
    assert latest["t"] <= time.monotonic() - born  # simulated time runs at real time: never ahead of it
    stamps = []
    session = client.session
    subscriber = session.declare_subscriber(
        "shokunin/sim/arm/state", lambda sample: stamps.append(json.loads(sample.payload.to_string())["t"])
    )
    assert eventually(lambda: len(stamps) > 1 and stamps[-1] - stamps[0] >= 1.0)  # a simulated second of states
    subscriber.undeclare()
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])  # messages per second of simulated time
    assert rate >= 245, rate


def test_a_trajectory_is_executed_in_time(paced):
    client, born = paced
    times = [0.0, 0.25, 0.5]
    positions = [HOME, [0.05] + HOME[1:], [0.1] + HOME[1:]]
    before = client.state("arm").message["t"]
    reply = client.request("arm", "move", {"times": times, "positions": positions})
    assert eventually(lambda: client.state("arm").message["done"] >= reply["trajectory"])
    done = client.state("arm").message
    assert done["t"] <= time.monotonic() - born  # paced at real time: never ahead of it (a load only slows it)
    assert 0.5 - 1e-9 <= done["t"] - before < 0.5 + 0.1  # in the arm's simulated time: as planned (to float rounding)
    assert done["q"][0] == pytest.approx(0.1)


@pytest.mark.parametrize(
    "positions,times,message",
    [
        (
            [HOME, [7.0] + HOME[1:]],
            [0.0, 10.0],
            r"sim/arm/move: point 1 puts joint 0 at 7.000 rad, outside \[-6.283, 6.283\]; nothing moved",
        ),
        ([HOME, [1.0] + HOME[1:]], [0.0, 0.1], "joint 0 at 10.00 rad/s, over its limit"),
        ([[0.5] + HOME[1:], [0.6] + HOME[1:]], [0.0, 1.0], "starts 0.5000 rad away from the arm"),
        ([HOME], [0.0], "expected 2 to 50000 times"),
    ],
)
def test_bad_trajectories_are_refused_and_nothing_moves(lockstep, positions, times, message):
    client = lockstep.client
    with pytest.raises(BusError, match=message):
        client.request("arm", "move", {"times": times, "positions": positions})
    lockstep.advance(0.05)
    assert client.state("arm").message["q"] == pytest.approx(HOME) and not client.state("arm").message["moving"]


def test_stop_holds_the_arm_where_it_is(lockstep):
    client = lockstep.client
    client.request("arm", "move", {"times": [0.0, 2.0], "positions": [HOME, [0.5] + HOME[1:]]})
    lockstep.advance(0.3)
    held = client.request("arm", "stop")["q"]
    lockstep.advance(0.2)
    assert client.state("arm").message["q"] == pytest.approx(held)
    assert 0.0 < held[0] < 0.5


def test_a_watch_that_raises_stops_the_arm_before_the_error_goes_on(lockstep):
    client = lockstep.client
    reply = client.request("arm", "move", {"times": [0.0, 2.0], "positions": [HOME, [0.5] + HOME[1:]]})

    def broken(state):
        raise ValueError("the watch broke")

    with pytest.raises(ValueError, match="the watch broke"):
        wait_done(client, reply["trajectory"], 2.0, threading.Event(), broken)
    lockstep.advance(0.1)
    state = client.state("arm").message
    assert not state["moving"] and state["q"][0] < 0.1  # stopped at once, not left to run to 0.5 rad


def test_halting_returns_once_the_state_shows_the_arm_held(lockstep):
    client = lockstep.client
    client.request("arm", "move", {"times": [0.0, 2.0], "positions": [HOME, [0.5] + HOME[1:]]})
    lockstep.advance(0.3)
    halt(client)  # waits on the run's clock: the simulated one
    state = client.state("arm").message  # read at once: a move planned from it starts where the arm is
    assert not state["moving"] and state["q"] == pytest.approx(client.request("arm", "stop")["q"], abs=1e-12)


def run_harness(tmp_path, root):
    h = Harness(tree_text(root), tmp_path, resources=Cell())  # in lockstep: the same on a loaded machine
    h.tree.setup(timeout=30)
    return h


def heard_leave(host, client) -> threading.Event:
    """Set once the arm's driver heard that ``client`` left the bus (after the arm itself was
    told: its callback came first)."""
    gone = threading.Event()
    host.arm.endpoint.watch_clients(lambda who: who == client.id and gone.set())
    return gone


def test_the_arm_stops_when_the_client_commanding_it_leaves_the_bus(lockstep):
    host, watcher = lockstep.host, lockstep.client
    commander = BusClient(open_session(connect=[lockstep.endpoint]))
    assert commander.wait_alive("arm", 5.0)
    left = heard_leave(host, commander)
    start = watcher.state("arm").message["q"]
    goal = [start[0] + 1.0, *start[1:]]
    commander.request("arm", "move", {"times": [0.0, 2.0], "positions": [start, goal]})
    lockstep.advance(0.3)
    assert watcher.state("arm").message["moving"]
    commander.close()
    commander.session.close()  # its liveliness token goes with the session
    assert left.wait(WALL_GUARD_S)  # the bus tells the driver in its own time; simulated time stands still
    where = watcher.state("arm").message["q"]
    lockstep.advance(0.004)  # one step of the arm
    state = watcher.state("arm").message
    assert not state["moving"] and state["q"] == pytest.approx(where)  # stopped at its next step, not one later
    assert "left the bus" in state["error"] and start[0] < state["q"][0] < goal[0] - 0.3
    lockstep.advance(0.1)
    assert watcher.state("arm").message["q"][0] == pytest.approx(state["q"][0])  # it holds


def test_another_client_leaving_does_not_stop_the_motion(lockstep):
    host, commander = lockstep.host, lockstep.client
    bystander = BusClient(open_session(connect=[lockstep.endpoint]))
    assert bystander.wait_alive("arm", 5.0)
    left = heard_leave(host, bystander)
    start = commander.state("arm").message["q"]
    reply = commander.request("arm", "move", {"times": [0.0, 0.5], "positions": [start, [start[0] + 0.2, *start[1:]]]})
    bystander.close()
    bystander.session.close()
    assert left.wait(WALL_GUARD_S)  # the driver heard it leave before the motion went on
    assert lockstep.wait_until(lambda: commander.state("arm").message["done"] >= reply["trajectory"], 1.0)
    assert commander.state("arm").message["q"][0] == pytest.approx(start[0] + 0.2)


def test_move_joints_reaches_its_goal_and_halting_stops_the_arm(tmp_path):
    h = run_harness(
        tmp_path,
        """
        Sequence:
          children:
            - MoveJoints: {goal: [0.2, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}
            - Timeout:
                seconds: 0.3
                child: {MoveJoints: {goal: [1.5, -1.2, 1.4, -1.8, -1.57, 0.0]}}
        """,
    )
    try:
        assert h.tick_until_done() == Status.FAILURE  # the second move timed out
        assert h.journal == [] or all(event != "error" for event, _ in h.journal)
        bus = h.context.resources.bus
        stopped = bus.state("arm").message["q"][0]
        assert 0.2 < stopped < 1.5
        with h.context.time.participating():
            h.context.time.sleep(0.2)  # of simulated time
        assert bus.state("arm").message["q"][0] == pytest.approx(stopped)  # halted: the arm holds
        assert not bus.state("arm").message["moving"]
    finally:
        h.context.resources.close()


def test_move_joints_refuses_a_goal_outside_the_limits_before_anything_moves(tmp_path):
    h = run_harness(tmp_path, "MoveJoints: {goal: [9.0, -1.2, 1.4, -1.8, -1.57, 0.0]}")
    try:
        assert h.tick_until_done() == Status.FAILURE
        assert "is outside the joint limits" in h.root.feedback_message
        bus = h.context.resources.bus
        with h.context.time.participating():
            h.context.time.sleep(0.1)  # of simulated time: the arm's states come
        assert bus.state("arm").message["q"] == pytest.approx(HOME)
    finally:
        h.context.resources.close()


@pytest.mark.parametrize("goal", ["[.nan, -1.2, 1.4, -1.8, -1.57, 0.0]", "[.inf, -1.2, 1.4, -1.8, -1.57, 0.0]"])
def test_a_non_finite_goal_is_refused_when_the_tree_loads(tmp_path, goal):
    (tmp_path / "t.yaml").write_text(tree_text(f"MoveJoints: {{goal: {goal}}}"))
    with pytest.raises(LoadError, match=r"port 'goal': (nan|inf) is not a finite number"):
        load_tree(tmp_path / "t.yaml")


@pytest.mark.parametrize("speed", ["0", "-0.5", "1.5"])  # NaN: refused as a number already
def test_a_speed_out_of_range_is_refused_when_the_tree_loads(tmp_path, speed):
    (tmp_path / "t.yaml").write_text(tree_text(f"MoveJoints: {{goal: {HOME}, speed: {speed}}}"))
    with pytest.raises(LoadError, match=r"speed must be in \(0, 1\]"):
        load_tree(tmp_path / "t.yaml")


def _finite_only(constant):
    raise ValueError(f"{constant} on the bus")


def ask(session, command: str, payload) -> dict:
    """A command sent by a plain zenoh client (no BusClient), its reply parsed as strict JSON."""
    replies = list(session.get(f"shokunin/sim/arm/{command}", payload=payload, timeout=10.0))
    return json.loads(replies[0].ok.payload.to_string(), parse_constant=_finite_only)


NAN_ROW = json.dumps({"times": [0.0, 1.0], "positions": [HOME, [float("nan")] * 6]})
STEPS = [HOME, [0.01] + HOME[1:], [0.01] + HOME[1:]]  # 1 rad/s, then at rest 10 ms later: 100 rad/s²


@pytest.mark.parametrize(
    "command,payload,message",
    [
        ("move", NAN_ROW, "sim/arm/move: not JSON \\(NaN is not a JSON number, at character"),
        ("move", f'{{"times": [0, Infinity], "positions": [{HOME}, {HOME}]}}', "Infinity is not a JSON number"),
        ("move", f'{{"times": [0, 1e400], "positions": [{HOME}, {HOME}]}}', "not JSON \\(number is infinity"),
        ("move", json.dumps({"times": [0.0, 0.01, 0.02], "positions": STEPS}), "accelerates joint 0 at 100.0 rad/s²"),
        (
            "move",
            json.dumps({"times": [i * 0.01 for i in range(50_001)], "positions": [HOME] * 50_001}),
            "expected 2 to 50000 times",
        ),
        ("move", " " * 4_000_001, "a request of 4000001 bytes, over the limit"),
        (
            "follow",
            json.dumps(
                {"positions": [[0.3, 0, 0.2], [0.5, 0, 0.2]], "orientation": np.eye(3).tolist(), "speed": 20.0}
                | {"force": 0.0, "compliant": False}
            ),
            r"speed must be in \(0, 0.25\] m/s",
        ),
        (
            "follow",
            json.dumps(
                {"positions": [[0.3, 0, 0.2], [0.5, 0, 0.2]], "orientation": (2 * np.eye(3)).tolist(), "speed": 0.1}
                | {"force": 1.0}
            ),
            "must be rotation matrices",
        ),
        ("comply", json.dumps({"axis": [1.0, 0.0], "stiffness_n_m": 300.0}), "axis must be 3 finite numbers"),
        ("comply", json.dumps({"axis": [2.0, 0.0, 0.0], "stiffness_n_m": 300.0}), "axis must be a unit vector"),
        ("comply", json.dumps({"axis": [1.0, 0.0, 0.0], "stiffness_n_m": 1e9}), "stiffness_n_m must lie in"),
    ],
)
def test_a_plain_client_cannot_make_the_arm_do_what_is_not_safe(lockstep, command, payload, message):
    client = lockstep.client
    reply = ask(client.session, command, payload)
    assert reply["ok"] is False and re.search(message, reply["error"]), reply
    lockstep.advance(0.05)
    state = client.state("arm").message
    assert state["q"] == pytest.approx(HOME) and not state["moving"]


def test_a_compliant_hold_yields_along_its_axis_stays_there_and_refuses_motion_until_stiffened(lockstep):
    host, client = lockstep.host, lockstep.client
    start = host.arm.robot.fk(np.array(HOME)).translation
    assert ask(client.session, "comply", json.dumps({"axis": [1.0, 0.0, 0.0], "stiffness_n_m": 300.0}))["ok"]
    with host.world.lock:
        host.world.yielded = 0.002  # the world's pull has drawn the tool 2 mm along x

    def moved():
        return host.arm.robot.fk(np.array(client.state("arm").message["q"])).translation - start

    lockstep.wait_until(lambda: np.linalg.norm(moved() - [0.002, 0.0, 0.0]) < 1e-4, simulated_s=1.0)
    assert moved() == pytest.approx([0.002, 0.0, 0.0], abs=1e-4)  # along the axis only
    q = client.state("arm").message["q"]
    move = json.dumps({"times": [0.0, 1.0], "positions": [q, q]})
    assert "holds compliant" in ask(client.session, "move", move)["error"]
    assert ask(client.session, "stiffen", "{}")["ok"]
    assert ask(client.session, "move", move)["ok"]
    held = client.state("arm").message["q"]
    assert held == pytest.approx(q, abs=1e-6)  # stiffened where it yielded to


def test_a_stop_is_not_held_up_by_a_move_being_checked_and_wins_over_it(lockstep):
    host, client = lockstep.host, lockstep.client
    checking, release = threading.Event(), threading.Event()
    check = host.arm._checked_trajectory

    def slow_check(request):  # a move as long to check as a large one: held until the stop is answered
        checking.set()
        release.wait(10.0)
        return check(request)

    host.arm._checked_trajectory = slow_check
    move = {"times": [0.0, 2.0], "positions": [HOME, [0.5] + HOME[1:]]}
    replies = []
    sender = threading.Thread(target=lambda: replies.append(ask(client.session, "move", json.dumps(move))))
    sender.start()
    assert checking.wait(10.0)
    stopped = ask(client.session, "stop", "{}")  # answered while the move is being checked
    release.set()
    sender.join(10.0)
    assert stopped["ok"] and replies[0]["error"].endswith("refused: a stop came after this move; nothing moved")
    lockstep.advance(0.05)
    assert not client.state("arm").message["moving"]


def test_killing_the_driver_process_mid_motion_ends_the_run_at_once_with_exit_3(tmp_path):
    endpoint = free_endpoint()
    drivers = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    watcher = None
    try:
        assert "serving" in drivers.stdout.readline()
        path = tmp_path / "t.yaml"
        path.write_text(tree_text("MoveJoints: {goal: [1.5, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 0.3}"))
        log = tmp_path / "j.jsonl"
        killed = []
        watcher = BusClient(open_session(connect=[endpoint]))

        def kill_mid_motion():  # once the arm is moving, and 0.3 s of its simulated time into the motion
            eventually(lambda: (s := watcher.state("arm")) is not None and s.message["moving"])
            began = watcher.state("arm").message["t"]
            eventually(lambda: watcher.state("arm").message["t"] >= began + 0.3)
            killed.append(time.monotonic())
            drivers.send_signal(signal.SIGKILL)

        threading.Thread(target=kill_mid_motion, daemon=True).start()
        started = time.monotonic()
        tree = load_tree(path)
        result = run_tree(
            tree,
            journal_path=str(log),
            resources=Cell.for_tree(tree, connect=(endpoint,)),
            stream=open(os.devnull, "w"),
        )
        assert result.exit_code == 3 and "driver lost: arm" in result.message
        events = [json.loads(line) for line in Path(log).read_text().splitlines()]
        assert [e for e in events if e.get("status") == "FAILURE"] == []  # not a task failure
        ended_after = events[-1]["t"] - (killed[0] - started)  # the journal's clock starts with the run
        print(f"run ended {ended_after * 1000:.0f} ms after the drivers were killed")
        assert "arm" in events[-1]["lost"] and ended_after < 1.0, ended_after
    finally:
        if watcher is not None:  # closed even when an assertion failed: its zenoh threads would outlive the tests
            watcher.close()
            watcher.session.close()
        drivers.kill()
        drivers.wait()


def test_a_non_positive_simulation_rate_is_refused(capsys):
    from shokunin.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["drivers", "--listen", free_endpoint(), "--rate", "0"])
    assert exit_info.value.code == 2
    assert "argument --rate: must be a finite number above 0" in capsys.readouterr().err


def test_a_force_mode_step_that_would_jump_to_another_ik_branch_stops_the_arm(lockstep, monkeypatch):
    import dataclasses

    import shokunin.drivers.arm as arm_module

    host, client = lockstep.host, lockstep.client
    pose = host.arm.robot.fk(np.array(HOME))
    path = [pose.translation.tolist(), (pose.translation + [0.0, 0.02, 0.0]).tolist()]
    request = {"positions": path, "orientation": pose.rotation.tolist(), "speed": 0.01, "force": 0.0}
    reply = client.request("arm", "follow", {**request, "compliant": False})
    solve = arm_module.solve_ik

    def another_branch(*args, **kwargs):  # every step lands a whole radian away on joint 0
        result = solve(*args, **kwargs)
        return dataclasses.replace(result, q=result.q + np.eye(6)[0])

    monkeypatch.setattr(arm_module, "solve_ik", another_branch)
    lockstep.wait_until(lambda: client.state("arm").message["error"], simulated_s=1.0)
    state = client.state("arm").message
    assert "force mode stopped: joint 0 would turn at" in state["error"] and not state["moving"], state
    assert state["trajectory"] == reply["trajectory"] and abs(state["q"][0] - HOME[0]) < 0.01  # it never jumped
