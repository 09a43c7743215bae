"""The zenoh bus: commands with replies and timeouts, latest states, liveliness, foreign clients."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from support import WALL_GUARD_S, eventually, tree_text

from shokunin.bus import BusClient, BusError, CommandError, DriverEndpoint, free_endpoint, open_session
from shokunin.drivers.host import DriverHost
from shokunin.runtime.errors import DeviceFault


@pytest.fixture()
def bus():
    endpoint = free_endpoint()
    server = open_session(listen=[endpoint])
    client_session = open_session(connect=[endpoint])
    client = BusClient(client_session)
    yield server, client, endpoint
    client.close()
    client_session.close()
    server.close()


def echo_driver(session):
    def move(request):
        if "q" not in request:
            raise CommandError("move needs 'q'")
        return {"accepted": request["q"]}

    return DriverEndpoint(session, "arm", {"move": move, "crash": lambda request: 1 / 0})


def test_a_reply_saying_the_device_goes_is_a_device_fault_before_its_liveliness_goes(bus):
    server, client, _ = bus

    def crash(request):
        raise CommandError("refused: crashed", lost=True)

    driver = DriverEndpoint(server, "arm", {"move": crash})
    assert client.wait_alive("arm", 5.0)
    with pytest.raises(DeviceFault, match="arm: sim/arm/move: refused: crashed"):
        client.request("arm", "move")
    assert client.alive("arm")  # its token is still there: the reply alone said so
    driver.close()


def test_a_wildcard_query_runs_no_command(bus):
    server, client, _ = bus
    served = []
    driver = DriverEndpoint(server, "gripper", {"open": lambda r: served.append("open"), "close": lambda r: {}})
    assert client.wait_alive("gripper", 5.0)
    for pattern in ("shokunin/sim/**", "shokunin/sim/gripper/*", "shokunin/*/gripper/open"):
        assert list(client.session.get(pattern, timeout=0.5)) == []
    assert served == []
    client.request("gripper", "open")  # its exact key
    assert served == ["open"]
    driver.close()


def test_a_command_gets_its_reply_and_errors_name_the_command(bus):
    server, client, _ = bus
    driver = echo_driver(server)
    assert client.wait_alive("arm", 5.0)
    assert client.request("arm", "move", {"q": [0.1, 0.2]}) == {"ok": True, "accepted": [0.1, 0.2]}
    with pytest.raises(BusError, match="sim/arm/move: move needs 'q'"):
        client.request("arm", "move", {})
    with pytest.raises(BusError, match="sim/arm/crash: ZeroDivisionError"):
        client.request("arm", "crash")
    assert client.request("arm", "move", {"q": [1]})["accepted"] == [1]  # the driver survived both
    driver.close()


def test_no_reply_from_a_device_not_on_the_bus_is_a_device_fault(bus):
    _, client, _ = bus
    with pytest.raises(DeviceFault, match="camera: capture: no reply, and camera is not on the bus"):
        client.request("camera", "capture", timeout_s=0.2)


def test_the_client_keeps_the_latest_state(bus):
    server, client, _ = bus
    driver = DriverEndpoint(server, "arm")
    assert client.state("arm") is None
    assert eventually(lambda: driver.heard(("state",)))  # the subscription reaches the publisher
    for i in range(50):
        driver.publish("state", {"seq": i})
    assert eventually(lambda: client.state("arm") is not None and client.state("arm").message["seq"] == 49)
    latest = client.state("arm")
    assert latest.message == {"seq": 49, "clock": "wall"} and time.monotonic() - latest.received < 5.0
    driver.close()


def test_losing_a_driver_is_noticed_within_200_ms(bus):
    server, client, _ = bus
    driver = DriverEndpoint(server, "gripper")
    assert client.wait_alive("gripper", 5.0)
    lost, told = [], threading.Event()
    client.on_lost(lambda device: (lost.append((device, time.monotonic())), told.set()))
    gone = time.monotonic()
    driver.close()
    told.wait(WALL_GUARD_S)  # a guard: how long it took is what the test measures, from its timestamp
    assert lost and lost[0][0] == "gripper" and lost[0][1] - gone < 0.2
    assert not client.alive("gripper")


def test_a_plain_zenoh_client_reads_the_state_and_sends_a_command(bus):
    server, _, endpoint = bus
    driver = echo_driver(server)
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    foreign = zenoh.open(config)
    received = []
    subscriber = foreign.declare_subscriber(
        "shokunin/sim/arm/state", lambda sample: received.append(json.loads(sample.payload.to_string()))
    )
    replies = list(foreign.get("shokunin/sim/arm/move", payload=json.dumps({"q": [0.5]}), timeout=2.0))
    assert json.loads(replies[0].ok.payload.to_string()) == {"ok": True, "accepted": [0.5]}
    driver.publish("state", {"q": [0.0, -1.2]})  # after a round trip: the subscription, declared before, is there
    bad = list(foreign.get("shokunin/sim/arm/move", payload="not json", timeout=2.0))
    assert json.loads(bad[0].ok.payload.to_string())["error"].startswith("sim/arm/move: not JSON")
    assert eventually(lambda: received)
    assert received == [{"q": [0.0, -1.2], "clock": "wall"}]  # every state says which clock its driver keeps
    subscriber.undeclare()
    foreign.close()
    driver.close()


def test_two_buses_on_one_machine_do_not_see_each_other():
    sessions = []
    try:
        first, second = free_endpoint(), free_endpoint()
        a_server, b_server = open_session(listen=[first]), open_session(listen=[second])
        a_client, b_client = BusClient(open_session(connect=[first])), BusClient(open_session(connect=[second]))
        sessions += [a_server, b_server, a_client.session, b_client.session]
        driver = DriverEndpoint(a_server, "arm")  # kept: a dropped token is undeclared
        assert a_client.wait_alive("arm", 5.0)
        assert not b_client.wait_alive("arm", 0.5)
        driver.close()
    finally:
        for session in sessions:
            session.close()


def test_a_plain_zenoh_client_drives_the_simulated_cell(tmp_path):
    """Without shokunin's helpers: read the arm's state, stop it, take a camera capture."""
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="cylinder")
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    foreign = zenoh.open(config)
    try:
        states = []
        subscriber = foreign.declare_subscriber(
            "shokunin/sim/arm/state", lambda sample: states.append(json.loads(sample.payload.to_string()))
        )
        assert eventually(lambda: len(states) >= 10)  # drivers served apart, paced at real time: 40 ms of states
        assert len(states[-1]["q"]) == 6 and states[-1]["moving"] is False and states[-1]["t"] > states[0]["t"]
        (reply,) = foreign.get("shokunin/sim/arm/stop", payload="{}", timeout=2.0)
        stopped = json.loads(reply.ok.payload.to_string())
        assert stopped["ok"] is True and np.allclose(stopped["q"], states[-1]["q"])
        (reply,) = foreign.get("shokunin/sim/camera/capture", payload="{}", timeout=10.0)
        fields = json.loads(reply.ok.attachment.to_string())
        assert fields["ok"] is True and fields["encoding"] == "float32-le xyz" and fields["frame"] == "camera"
        points = np.frombuffer(reply.ok.payload.to_bytes(), dtype="<f4").reshape(-1, 3)
        assert len(points) == fields["count"] > 500_000
        assert np.median(points[:, 2]) == pytest.approx(0.7, abs=0.05)  # mostly the table, 0.7 m below the camera
        subscriber.undeclare()
    finally:
        foreign.close()
        host.close()


def test_two_runs_with_embedded_drivers_run_side_by_side(tmp_path):
    """Each run picks its own free ports: two at once on one machine move their own arms."""
    runs = []
    for name, goal in (("a", 0.3), ("b", -0.3)):
        tree = tmp_path / f"{name}.yaml"
        tree.write_text(tree_text(f"MoveJoints: {{goal: [{goal}, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}}"))
        journal = tmp_path / f"{name}.jsonl"
        command = [sys.executable, "-m", "shokunin.cli", "run", str(tree), "--journal", str(journal)]
        runs.append((subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True), journal))
    for process, journal in runs:
        output, _ = process.communicate(timeout=120)
        assert process.returncode == 0, output
        result = [json.loads(line) for line in journal.read_text().splitlines()][-1]
        assert result["event"] == "result" and result["status"] == "SUCCESS"


def test_the_first_client_to_command_a_device_holds_it_until_it_leaves(bus):
    server, _, endpoint = bus
    served = []
    driver = DriverEndpoint(server, "arm", {"move": lambda r: served.append(r.get("client")), "stop": lambda r: {}})
    first, second = (BusClient(open_session(connect=[endpoint])) for _ in range(2))
    assert first.wait_alive("arm", 5.0) and second.wait_alive("arm", 5.0)
    first.request("arm", "move")
    with pytest.raises(DeviceFault, match="refused: another client holds arm; nothing done"):
        second.request("arm", "move")
    second.request("arm", "stop")  # anyone may stop a device
    reply = json.loads(
        next(iter(second.session.get("shokunin/sim/arm/move", payload="{}", timeout=5.0))).ok.payload.to_string()
    )
    assert reply["ok"] is False and reply["held"] is True  # a plain client is told it is held
    first.close()
    first.session.close()  # its liveliness token goes, and the lease with it
    assert eventually(lambda: driver.holder is None)
    second.request("arm", "move")
    assert served == [first.id, second.id]
    second.close()
    second.session.close()
    driver.close()


def test_a_plain_client_on_the_bus_holds_a_device_until_it_releases_it(bus):
    server, client, _ = bus
    driver = DriverEndpoint(server, "gripper", {"open": lambda r: {}})
    plain, me = client.session, "0123456789abcdef"  # a client id of its own, declared as docs/bus.md says
    token = plain.liveliness().declare_token(f"shokunin/sim/clients/{me}")
    assert client.wait_alive("gripper", 5.0)
    attachment = json.dumps({"client": me, "secret": "a secret of its own"})

    def ask(command):
        replies = plain.get(f"shokunin/sim/gripper/{command}", payload="{}", attachment=attachment, timeout=5.0)
        return json.loads(next(iter(replies)).ok.payload.to_string())

    assert ask("open")["ok"] and driver.holder == me
    with pytest.raises(DeviceFault, match="another client holds gripper"):
        client.request("gripper", "open")
    assert ask("release") == {"ok": True, "released": True} and driver.holder is None
    client.request("gripper", "open")
    assert driver.holder == client.id
    token.undeclare()
    driver.close()


def test_the_lease_is_the_holding_session_s_and_cannot_be_borrowed_by_naming_its_holder(bus):
    """The lease comes from the session's attachment, with its secret, never from the payload;
    a refusal does not name the holder."""
    server, _, endpoint = bus
    served = []
    driver = DriverEndpoint(server, "arm", {"move": lambda r: served.append(r.get("client"))})
    holder = BusClient(open_session(connect=[endpoint]))
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    plain = zenoh.open(config)
    me = str(plain.info.zid())
    token = plain.liveliness().declare_token(f"shokunin/sim/clients/{me}")
    try:
        assert holder.wait_alive("arm", 5.0)
        holder.request("arm", "move")

        def ask(payload, attachment=None):
            text = json.dumps(attachment) if attachment is not None else None
            (reply,) = plain.get("shokunin/sim/arm/move", payload=json.dumps(payload), attachment=text, timeout=5.0)
            return json.loads(reply.ok.payload.to_string())

        refused = ask({})
        assert refused["ok"] is False and "another client holds arm" in refused["error"]
        assert holder.id not in json.dumps(refused)  # the refusal does not give the holder's id away
        for payload, attachment in (
            ({"client": holder.id}, None),  # its id in the payload
            ({"client": holder.id}, {"client": me, "secret": "mine"}),  # the payload does not override the session
            ({}, {"client": holder.id}),  # its id, which its liveliness token shows, without its secret
            ({}, {"client": holder.id, "secret": "a guess"}),
        ):
            reply = ask(payload, attachment)
            assert reply["ok"] is False and reply["held"] is True, (payload, attachment)
        assert served == [holder.id]  # only the holder's move ran
    finally:
        token.undeclare()
        plain.close()
        holder.close()
        holder.session.close()
        driver.close()
