"""Bus security: mutual TLS, passwords and access control from one file, with certificates made
here; peers without them, or with another CA's, reach nothing."""

import subprocess
import sys

import pytest
import zenoh
from support import eventually, tree_text

from shokunin.bus import BusClient, BusError, DriverEndpoint, free_endpoint, open_session
from shokunin.cli import main
from shokunin.pki import make_cell_keys
from shokunin.runtime.errors import LoadError
from shokunin.security import is_loopback, load_security

PEERS = ("drivers", "runner", "viewer", "tooling")
DRIVERS = """tls: {ca: ca.pem, certificate: drivers.pem, key: drivers.key}
user: drivers
password_file: drivers.password
users: users.txt
access:
  - {names: [runner], may: command}
  - {names: [tooling], may: command, devices: [gripper]}
  - {names: [viewer], may: watch}
"""


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    """A cell's keys, and a rogue CA's with the same peer names."""
    cell = make_cell_keys(tmp_path_factory.mktemp("cell"), PEERS)
    (cell / "drivers.yaml").write_text(DRIVERS)
    (cell / "tooling.yaml").write_text((cell / "runner.yaml").read_text().replace("runner", "tooling"))
    rogue = make_cell_keys(tmp_path_factory.mktemp("rogue"), ("runner",))
    return cell, rogue


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/127.0.0.1", "tls/localhost")


@pytest.fixture()
def secure_cell(keys):
    """Drivers behind the cell's security: an arm and a gripper that count what they serve."""
    cell, _ = keys
    endpoint = tls_endpoint()
    session = open_session(listen=[endpoint], security=load_security(cell / "drivers.yaml"))
    served = []
    arm = DriverEndpoint(session, "arm", {"move": lambda r: served.append("move")})
    gripper = DriverEndpoint(session, "gripper", {"open": lambda r: served.append("open")})
    yield endpoint, served, arm
    gripper.close()
    arm.close()
    session.close()


def connect(endpoint, security_file=None) -> BusClient:
    security = load_security(security_file) if security_file else None
    return BusClient(open_session(connect=[endpoint], security=security))


def close(client: BusClient) -> None:
    client.close()
    client.session.close()


def test_the_runner_commands_and_a_viewer_only_watches(keys, secure_cell):
    cell, _ = keys
    endpoint, served, arm = secure_cell
    runner, viewer = connect(endpoint, cell / "runner.yaml"), connect(endpoint, cell / "viewer.yaml")
    try:
        assert runner.wait_alive("arm", 10.0) and viewer.wait_alive("arm", 10.0)
        runner.request("arm", "move")
        assert served == ["move"]
        runner.state("arm"), viewer.state("arm")  # subscribe both

        def seen_by_both():  # a state published until both have it (their subscriptions reach the arm meanwhile)
            arm.publish("state", {"q": [0.0]})
            return viewer.state("arm") is not None and runner.state("arm") is not None

        assert eventually(seen_by_both, poll_s=0.05)
        assert viewer.state("arm").message == {"q": [0.0], "clock": "wall"} == runner.state("arm").message
        with pytest.raises(BusError, match="no reply"):
            viewer.request("arm", "move", timeout_s=0.5)
        with pytest.raises(BusError, match="no reply"):
            viewer.request("gripper", "open", timeout_s=0.5)
        assert served == ["move"]  # the viewer's commands never reached a driver
    finally:
        close(viewer)
        close(runner)


def test_a_grant_names_the_devices_a_peer_may_command(keys, secure_cell):
    cell, _ = keys
    endpoint, served, _ = secure_cell
    tooling = connect(endpoint, cell / "tooling.yaml")
    try:
        assert tooling.wait_alive("gripper", 10.0) and tooling.wait_alive("arm", 10.0)
        tooling.request("gripper", "open")
        with pytest.raises(BusError, match="no reply"):
            tooling.request("arm", "move", timeout_s=0.5)
        assert served == ["open"]
    finally:
        close(tooling)


@pytest.mark.parametrize("who", ["no certificates", "another CA", "a wrong password"])
def test_a_peer_without_the_cells_keys_reaches_nothing(keys, secure_cell, tmp_path, who):
    cell, rogue = keys
    endpoint, served, _ = secure_cell
    if who == "no certificates":  # a plain zenoh peer, as any script would open one
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", f'["{endpoint}"]')
        session = zenoh.open(config)
        client = BusClient(session)
    else:
        security = rogue / "runner.yaml"
        if who == "a wrong password":
            (tmp_path / "wrong.password").write_text("guess\n")
            text = (cell / "runner.yaml").read_text().replace("runner.password", str(tmp_path / "wrong.password"))
            security = cell / "wrong-password.yaml"
            security.write_text(text)
        client = connect(endpoint, security)
    try:
        assert not client.wait_alive("arm", 2.0)
        assert list(client.session.get("shokunin/sim/arm/move", payload="{}", timeout=1.0)) == []
        assert served == []
    finally:
        close(client)


def test_a_security_file_names_what_is_wrong_and_where_without_quoting_a_password(keys, tmp_path):
    cell, _ = keys
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        f"tls: {{ca: {cell}/ca.pem, certificate: missing.pem, key: {cell}/runner.key}}\n"
        "user: runner\npassword: hunter2\ncolour: blue\naccess:\n  - {names: [viewer], may: drive}\n"
    )
    with pytest.raises(LoadError) as error:
        load_security(bad)
    message = str(error.value)
    assert "bad.yaml:1:" in message and "tls.certificate: no file" in message
    assert "bad.yaml:4:1: unknown field 'colour'" in message
    assert "bad.yaml:6:" in message and "'may' is one of command, watch, serve, got 'drive'" in message
    assert "hunter2" not in message
    bad.write_text("user: runner\n")
    with pytest.raises(LoadError, match="needs 'tls'.*\n.*needs one of 'password' and 'password_file'"):
        load_security(bad)


def test_with_security_every_endpoint_is_tls(keys):
    cell, _ = keys
    with pytest.raises(LoadError, match="tcp/127.0.0.1:7447: with a bus security file, endpoints are tls/"):
        open_session(connect=["tcp/127.0.0.1:7447"], security=load_security(cell / "runner.yaml"))


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tls/localhost:7447", True),
        ("tcp/[::1]:7447", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/192.168.1.20:7447", False),
        ("tcp/robot-cell:7447", False),
        ("tcp/127.0.0.1:7447#iface=eth0", True),
    ],
)
def test_loopback_endpoints_are_told_from_reachable_ones(endpoint, loopback):
    assert is_loopback(endpoint) is loopback


def test_drivers_refuse_a_listen_beyond_this_machine_without_security(capsys, tmp_path):
    assert main(["drivers", "--listen", "tcp/0.0.0.0:7447"]) == 2
    assert "tcp/0.0.0.0:7447 can be reached from other machines: give --security FILE" in capsys.readouterr().err
    tree = tmp_path / "t.yaml"
    tree.write_text(tree_text("AlwaysSuccess"))
    assert main(["run", str(tree), "--security", str(tmp_path / "s.yaml")]) == 2
    assert "--security: is for --connect" in capsys.readouterr().err


def test_a_run_connects_to_secure_drivers_with_its_own_file(keys, tmp_path):
    """`shokunin drivers --security` and `shokunin run --connect --security`: the same files
    `shokunin certs` writes, a tree that moves the arm."""
    cell, _ = keys
    endpoint = tls_endpoint()
    drivers = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint, "--security", cell / "drivers.yaml"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving" in drivers.stdout.readline()
        for peer, goal, status in [
            ("runner", 0.4, 0),
            ("viewer", 0.2, 3),
        ]:  # the viewer sees the arm, reaches no command
            tree = tmp_path / f"{peer}.yaml"
            tree.write_text(tree_text(f"MoveJoints: {{goal: [{goal}, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}}"))
            run = ["run", str(tree), "--connect", endpoint, "--timeout", "60", "--security", str(cell / f"{peer}.yaml")]
            assert main(run) == status, peer
    finally:
        drivers.terminate()
        drivers.wait(30)


def test_a_commanding_peer_cannot_pose_as_a_device(keys, secure_cell):
    """Only a drivers process puts states and holds a device's liveliness token: a runner's
    state or ``alive`` token never reaches the drivers, its own client token does."""
    cell, _ = keys
    endpoint, _, arm = secure_cell
    heard = []
    states = arm.session.declare_subscriber("shokunin/sim/arm/state", lambda s: heard.append("state"))
    tokens = arm.session.liveliness().declare_subscriber("shokunin/sim/**", lambda s: heard.append(str(s.key_expr)))
    runner = connect(endpoint, cell / "runner.yaml")
    try:
        assert runner.wait_alive("arm", 10.0)
        fake = runner.session.liveliness().declare_token("shokunin/sim/camera/alive")
        for _ in range(10):
            runner.session.put("shokunin/sim/arm/state", '{"q": [9.0]}')
        runner.request("arm", "move")  # a round trip behind them on the one link: what got through has arrived
        assert heard == [f"shokunin/sim/clients/{runner.id}"]
        fake.undeclare()
    finally:
        close(runner)
        states.undeclare()
        tokens.undeclare()


@pytest.mark.parametrize("peer", ["../outside", "a/b", ""])
def test_certs_refuses_a_peer_name_that_would_write_outside_its_folder(tmp_path, capsys, peer):
    assert main(["certs", str(tmp_path / "cell"), "--peer", peer]) == 2
    assert "a peer is named by letters, digits" in capsys.readouterr().err
    assert not (tmp_path / "outside.pem").exists() and not (tmp_path / "cell").exists()
