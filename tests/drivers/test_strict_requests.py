"""Every driver reads a request's numbers strictly (shokunin.bus.number and its kin): JSON
numbers only, never strings, booleans or null, and a motion of bounded length. A malformed request
from a plain zenoh client is refused naming its field, and nothing moves."""

import json

import numpy as np
import pytest
import zenoh
from support import Lockstep, eventually

from shokunin.bus import free_endpoint
from shokunin.drivers.host import DriverHost

HOME = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]


def plain_session(endpoint):
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(config)


@pytest.fixture(scope="module")
def lockstep():
    """The drawing cell in lockstep with the tests, and a client that reads its states."""
    cell = Lockstep()
    yield cell
    cell.close()


@pytest.fixture(scope="module")
def cell(lockstep):
    """The drawing cell, a plain zenoh session that commands it and a client that reads its states."""
    plain = plain_session(lockstep.endpoint)
    yield lockstep, plain, lockstep.client
    plain.close()


def ask(plain, device, command, request):
    (reply,) = plain.get(f"shokunin/sim/{device}/{command}", payload=json.dumps(request), timeout=10.0)
    return json.loads(reply.ok.payload.to_string())


def refused_and_still(cell, device, command, request, expected):
    """The request is refused naming what was wrong, and the arm has not moved."""
    lockstep, plain, watcher = cell
    before = watcher.state("arm").message
    reply = ask(plain, device, command, request)
    assert reply["ok"] is False and expected in reply["error"], reply
    lockstep.advance(0.05)
    state = watcher.state("arm").message
    assert state["trajectory"] == before["trajectory"] and not state["moving"]
    assert state["q"] == pytest.approx(HOME)


STRINGS = [str(v) for v in HOME]


@pytest.mark.parametrize(
    "request_,expected",
    [
        ({"times": ["0", "1"], "positions": [STRINGS, STRINGS]}, "'times' holds '0', which is not a number"),
        ({"times": [0, 1], "positions": [STRINGS, STRINGS]}, "'positions' holds '0.0', which is not a number"),
        ({"times": [False, True], "positions": [HOME, HOME]}, "'times' holds False"),
        ({"times": [0, " 1 "], "positions": [HOME, HOME]}, "'times' holds ' 1 '"),
        ({"times": [0, 1], "positions": [HOME, [True, *HOME[1:]]]}, "'positions' holds True"),
        ({"times": [0, None], "positions": [HOME, HOME]}, "'times' holds None"),
        ({"times": "0 1", "positions": [HOME, HOME]}, "'times' must be a list of numbers"),
        ({"times": [0, 1], "positions": [HOME, HOME[:3]]}, "'positions' must have rows of one length"),
        ({"positions": [HOME, HOME]}, "'times' is missing"),
        ({"times": [0, 1e308], "positions": [HOME, HOME]}, "a move of 1e+308 s, over the limit of 600 s"),
    ],
)
def test_a_move_takes_json_numbers_only_and_ends(cell, request_, expected):
    refused_and_still(cell, "arm", "move", request_, expected)


def follow_from_home(host):
    """A force-mode path the arm would follow from where it stands, 35 mm along y."""
    tcp = host.arm.robot.fk(np.array(HOME))
    path = [(tcp.translation + [0.0, 0.005 * k, 0.0]).tolist() for k in range(8)]
    return {"positions": path, "orientation": tcp.rotation.tolist(), "speed": 0.05, "force": 0.0}


@pytest.mark.parametrize(
    "change,expected",
    [
        ({"speed": "0.05"}, "'speed' must be a finite number, got '0.05'"),
        ({"force": True}, "'force' must be a finite number, got True"),
        ({"force": None}, "'force' must be a finite number, got None"),
        ({"stroke": "1"}, "'stroke' must be a whole number, got '1'"),
        ({"first_point": 1.5}, "'first_point' must be a whole number, got 1.5"),
        ({"first_point": True}, "'first_point' must be a whole number, got True"),
        ({"compliant": "false"}, "'compliant' must be true or false, got 'false'"),
        ({"axis": [0, 0, True]}, "'axis' holds True"),
        ({"speed": 1e-9}, "over the limit of 600 s"),  # 35 mm in a year
    ],
)
def test_a_force_mode_path_takes_json_numbers_only_and_ends(cell, change, expected):
    refused_and_still(cell, "arm", "follow", {**follow_from_home(cell[0].host), **change}, expected)


def test_a_force_mode_path_s_arrays_take_json_numbers_only(cell):
    good = follow_from_home(cell[0].host)
    rotation = good["orientation"]
    positions = [list(p) for p in good["positions"]]
    positions[3][1] = str(positions[3][1])
    refused_and_still(cell, "arm", "follow", {**good, "positions": positions}, "'positions' holds '")
    turned = [[list(row) for row in rotation] for _ in positions]
    turned[2][0][0] = False
    refused_and_still(cell, "arm", "follow", {**good, "orientations": turned}, "'orientations' holds False")
    written = [[str(v) for v in row] for row in rotation]
    refused_and_still(cell, "arm", "follow", {**good, "orientation": written}, "'orientation' holds '")


@pytest.mark.parametrize(
    "request_,expected",
    [
        ({"axis": ["1", 0, 0], "stiffness_n_m": 300.0}, "'axis' holds '1'"),
        ({"axis": [1, 0, 0], "stiffness_n_m": True}, "'stiffness_n_m' must be a finite number, got True"),
    ],
)
def test_a_compliant_hold_takes_json_numbers_only(cell, request_, expected):
    refused_and_still(cell, "arm", "comply", request_, expected)


def test_the_trace_is_cleared_only_by_true(cell):
    _, plain, _ = cell
    reply = ask(plain, "ft", "trace", {"clear": "no"})
    assert reply["ok"] is False and "'clear' must be true or false, got 'no'" in reply["error"]
    assert ask(plain, "ft", "trace", {"clear": True})["ok"] is True


def test_a_bend_takes_json_numbers_only_and_nothing_turns():
    lockstep = Lockstep(scene="bend")
    plain = plain_session(lockstep.endpoint)
    watcher = lockstep.client
    try:
        assert ask(plain, "bender", "home", {})["ok"]  # homed: only the numbers stand in a bend's way
        assert lockstep.wait_until(lambda: watcher.state("bender").message["homed"], simulated_s=60.0)
        before = watcher.state("bender").message
        for request, expected in (
            ({"angle_deg": "90"}, "'angle_deg' must be a finite number, got '90'"),
            ({"angle_deg": True}, "'angle_deg' must be a finite number, got True"),
            ({"angle_deg": 30, "speed_deg_s": "45"}, "'speed_deg_s' must be a finite number, got '45'"),
            ({}, "'angle_deg' is missing"),
        ):
            reply = ask(plain, "bender", "bend", request)
            assert reply["ok"] is False and expected in reply["error"], reply
        lockstep.advance(0.8)
        after = watcher.state("bender").message
        assert after["motion"] == before["motion"] and after["angle_deg"] == before["angle_deg"]
    finally:
        plain.close()
        lockstep.close()


def test_a_path_that_starts_a_point_before_its_stroke_is_taken():
    """DrawStroke's path starts at the approach, the point before the stroke's first: first_point -1."""
    endpoint = free_endpoint()
    host = DriverHost([endpoint])
    plain = plain_session(endpoint)
    try:
        assert eventually(lambda: list(plain.liveliness().get("shokunin/sim/arm/alive", timeout=5.0)))
        reply = ask(plain, "arm", "follow", {**follow_from_home(host), "first_point": -1, "stroke": 0})
        assert reply["ok"] is True and reply["duration_s"] == pytest.approx(0.7), reply
    finally:
        plain.close()
        host.close()
