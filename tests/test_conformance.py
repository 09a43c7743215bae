"""``shokunin conformance`` (shokunin.conformance): our drivers pass every check, with and without
--motion, and without it the arm stays put; a driver that breaks the contract fails the checks it
breaks; nothing that answers is exit 2, never a hang."""

import json
import threading
import time

import pytest
import zenoh

from shokunin import conformance
from shokunin.bus import free_endpoint
from shokunin.cli import main
from shokunin.drivers.host import DriverHost

CHECKS = ("alive", "state schema", "state rate", "reply release", "reply capture", "reply trace", "wildcard")
MOTION = conformance.MOTION


@pytest.fixture(scope="module", params=["native", "mujoco"])
def native(request):
    """Our drawing cell's drivers, paced at real time, as `shokunin drivers` serves them, on
    either engine."""
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="cylinder", engine=request.param)
    yield endpoint, host
    host.close()


def results(output: str) -> dict[tuple[str, str], str]:
    """The table's result of each (check, device), read by the header's columns."""
    header, *lines, _summary = output.strip().splitlines()
    device, result, seen = (header.index(name) for name in ("device", "result", "seen"))
    return {(line[:device].strip(), line[device:result].strip()): line[result:seen].strip() for line in lines}


def test_the_native_cell_passes_every_check_and_nothing_moves_without_motion(native, capsys):
    endpoint, host = native
    before = host.arm.configuration().copy()
    assert main(["conformance", "--connect", endpoint]) == 0
    output = capsys.readouterr().out
    still = 0.0 if host.engine is None else 1e-9  # MuJoCo's servos hold it to rounding
    assert abs(host.arm.configuration() - before).max() <= still  # not a motion
    table = results(output)
    assert set(table.values()) == {"pass"}, output
    checks = {check for check, _ in table}
    assert checks >= {*CHECKS, *(f"bad input {case.name}" for case in conformance.BAD_INPUTS)}, output
    assert not checks & set(MOTION)


def test_the_native_cell_passes_the_motion_checks_too(native, capsys):
    endpoint, host = native
    assert main(["conformance", "--connect", endpoint, "--devices", "arm,gripper", "--motion"]) == 0
    table = results(capsys.readouterr().out)
    assert all(table[check, "arm"] == "pass" for check in MOTION), table
    assert {device for _, device in table} == {"arm", "gripper", "*"}  # only the devices asked


class BadArm:
    """A lab's arm driver, written without shokunin, that breaks the contract: it answers every
    query (a wildcard too) with a move's reply, takes a NaN or off-limit move and reports it
    moved, and its state lacks ``path_point`` and ``clock``."""

    def __init__(self, endpoint: str):
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
        self.session = zenoh.open(config)
        self.q, self.moving, self.trajectory = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0], False, 0
        self.queryable = self.session.declare_queryable("shokunin/sim/arm/*", self.answer)
        self.token = self.session.liveliness().declare_token("shokunin/sim/arm/alive")
        self.running = True
        self.publisher = threading.Thread(target=self.publish)
        self.publisher.start()

    def answer(self, query: zenoh.Query) -> None:
        command = str(query.key_expr).rsplit("/", 1)[1]
        self.moving = command != "stop"
        if self.moving:
            self.q, self.trajectory = [self.q[0] + 0.01, *self.q[1:]], self.trajectory + 1
        reply = {"ok": True, "trajectory": self.trajectory, "duration_s": 1.0}
        query.reply("shokunin/sim/arm/move" if command == "**" else query.key_expr, json.dumps(reply))

    def publish(self) -> None:
        publisher = self.session.declare_publisher("shokunin/sim/arm/state")
        while self.running:
            state = {
                "t": 0.0,
                "q": self.q,
                "moving": self.moving,
                "trajectory": self.trajectory,
                "done": 0,
                "error": "",
            }
            publisher.put(json.dumps(state))
            time.sleep(0.004)
        publisher.undeclare()

    def close(self) -> None:
        self.running = False
        self.publisher.join()
        self.token.undeclare()
        self.queryable.undeclare()
        self.session.close()


def test_a_driver_that_breaks_the_contract_fails_the_checks_it_breaks(capsys):
    endpoint = free_endpoint()
    arm = BadArm(endpoint)
    try:
        assert main(["conformance", "--connect", endpoint, "--motion"]) == 1
    finally:
        arm.close()
    table = results(capsys.readouterr().out)
    assert table["alive", "arm"] == "pass"
    for check in ("state schema", "reply release", "bad input nan", "bad input off-limit", "bad input not JSON"):
        assert table[check, "arm"] == "fail", (check, table)
    assert table["wildcard", "*"] == table["wildcard runs nothing", "arm"] == "fail"
    assert all(table[check, "arm"] == "skip" for check in MOTION), table  # an arm whose state is off is not moved


def test_nothing_answering_is_a_clear_exit_2_without_a_hang(monkeypatch, capsys):
    monkeypatch.setattr(conformance, "CONNECT_S", 0.5)
    started = time.monotonic()
    assert main(["conformance", "--connect", free_endpoint()]) == 2
    assert "nothing answers at tcp/127.0.0.1:" in capsys.readouterr().err
    assert time.monotonic() - started < 10.0
