"""A run recorded as MCAP (shokunin.recording), read back with the mcap library's own readers:
the draw tree's journal and bus messages, the tree and its params; a recording killed mid-run."""

import io
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from mcap.reader import make_reader

from shokunin.cell import Cell
from shokunin.recording import JOURNAL, RECORDED_POINTS, read_messages
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree


@pytest.fixture(scope="module")
def draw(tmp_path_factory):
    folder = tmp_path_factory.mktemp("draw")
    spec = load_tree("draw", {})
    result = run_tree(
        spec,
        journal_path=str(folder / "run.jsonl"),
        record_path=str(folder / "run.mcap"),
        stream=io.StringIO(),
        resources=Cell.for_tree(spec, rate=None),
    )
    journal = [json.loads(line) for line in (folder / "run.jsonl").read_text().splitlines()]
    return result, journal, folder / "run.mcap"


def test_every_journal_event_is_recorded_in_order_and_every_channel_has_a_schema(draw):
    result, journal, path = draw
    assert result.status == "SUCCESS", result.message
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(1 for _ in read_messages(path))
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object", channel.topic
        events = [json.loads(m.data) for _, c, m in reader.iter_messages() if c.topic == JOURNAL]
    assert [e["event"] for e in events] == [e["event"] for e in journal]
    assert [e.get("node") for e in events] == [e.get("node") for e in journal]
    assert events[-1]["status"] == "SUCCESS" and events[-1]["trace_rmse_mm"] == journal[-1]["trace_rmse_mm"]


def test_the_bus_both_ways_the_tree_and_what_it_ran_with_are_recorded(draw):
    _, _, path = draw
    topics = Counter(topic for topic, _, _ in read_messages(path))
    assert topics["shokunin/sim/arm/state"] > 1000  # 250 Hz of the run's simulated time
    assert topics["shokunin/sim/ft/state"] > 1000
    assert topics["shokunin/sim/arm/move"] == topics["shokunin/sim/arm/move/reply"] > 0  # each command, its reply
    assert topics["shokunin/sim/arm/follow"] == topics["shokunin/sim/arm/follow/reply"] == 1  # the drawing
    replies = [m for t, m, _ in read_messages(path) if t == "shokunin/sim/camera/capture/reply"]
    assert replies and all(m["ok"] and m["data_bytes"] > 0 for m in replies)  # a binary reply: its length
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert attachments["draw.yaml"].data.startswith(b"tree: draw")
    assert b'<root BTCPP_format="4"' in attachments["draw.xml"].data
    assert json.loads(metadata["run"]["seed"]) == 0 and json.loads(metadata["run"]["scene"]) == "cylinder"


def test_the_tool_the_joints_the_wrench_and_the_captures_are_shown_in_foxglove_s_schemas(draw):
    import base64

    import numpy as np

    _, _, path = draw
    by_topic: dict[str, list] = {}
    schemas = {}
    for topic, message, schema in read_messages(path):
        by_topic.setdefault(topic, []).append(message)
        schemas[topic] = schema
    states = by_topic["shokunin/sim/arm/state"]
    assert schemas["/arm/tcp"] == "foxglove.PoseInFrame" and len(by_topic["/arm/tcp"]) == len(states)
    assert [m["position"] for m in by_topic["/arm/joints"]] == [m["q"] for m in states]
    for pose in by_topic["/arm/tcp"][::200]:
        quaternion = [pose["pose"]["orientation"][axis] for axis in "xyzw"]
        assert np.linalg.norm(quaternion) == pytest.approx(1.0) and pose["frame_id"] == "world"
    wrenches = by_topic["/ft/wrench"]
    assert len(wrenches) == len(by_topic["shokunin/sim/ft/state"]) and max(abs(w["force"]["z"]) for w in wrenches) > 1.0
    replies = by_topic["shokunin/sim/camera/capture/reply"]
    clouds = by_topic["/camera/points"]
    assert schemas["/camera/points"] == "foxglove.PointCloud" and len(clouds) == len(replies)
    for cloud, reply in zip(clouds, replies, strict=True):
        assert reply["data_bytes"] == 12 * reply["count"] > 12 * RECORDED_POINTS  # a camera's full capture
        points = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
        every = -(-reply["count"] // RECORDED_POINTS)
        assert len(points) == -(-reply["count"] // every) <= RECORDED_POINTS  # every k-th point of it
        assert np.isfinite(points).all() and 0.1 < np.median(points[:, 2]) < 3.0  # metres before the camera


TREE = """tree: long
root:
  Sequence:
    children:
      - MoveJoints: {goal: [1.5, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 0.05}
"""


def test_a_recording_killed_mid_run_reads_up_to_its_last_chunk(tmp_path):
    (tmp_path / "long.yaml").write_text(TREE)
    path = tmp_path / "run.mcap"
    command = [sys.executable, "-m", "shokunin.cli", "run", str(tmp_path / "long.yaml"), "--record", str(path)]
    run = subprocess.Popen(
        [*command, "--rate", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        end = time.monotonic() + 120.0
        while time.monotonic() < end and (not path.exists() or path.stat().st_size < 150_000):
            time.sleep(0.1)  # a few chunks of states written
        assert run.poll() is None, "the run ended before it could be killed"
        os.kill(run.pid, signal.SIGKILL)
        run.wait(10)
    finally:
        if run.poll() is None:
            run.kill()
    messages = list(read_messages(path))
    states = [m for topic, m, _ in messages if topic == "shokunin/sim/arm/state"]
    assert len(states) > 100
    assert [m["t"] for m in states] == sorted(m["t"] for m in states)
    assert [m["event"] for topic, m, _ in messages if topic == JOURNAL][0] == "start"


def test_the_drivers_record_their_side_of_the_bus_both_ways(tmp_path):
    """``shokunin drivers --record``: a run connected to them; the drivers' file holds the run's
    commands as they arrived and the replies they sent, and their states."""
    from shokunin.bus import free_endpoint

    endpoint = free_endpoint()
    cli = [sys.executable, "-m", "shokunin.cli"]
    record = tmp_path / "drivers.mcap"
    drivers = subprocess.Popen(
        [*cli, "drivers", "--listen", endpoint, "--record", str(record)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert "drivers serving" in drivers.stdout.readline()
        (tmp_path / "move.yaml").write_text(TREE.replace("speed: 0.05", "speed: 1.0"))
        run = subprocess.run(
            [*cli, "run", str(tmp_path / "move.yaml"), "--connect", endpoint],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert run.returncode == 0, run.stdout + run.stderr
    finally:
        drivers.send_signal(signal.SIGINT)
        drivers.wait(30)
    messages = list(read_messages(record))
    topics = Counter(topic for topic, _, _ in messages)
    moves = [m for topic, m, _ in messages if topic == "shokunin/sim/arm/move"]
    replies = [m for topic, m, _ in messages if topic == "shokunin/sim/arm/move/reply"]
    assert len(moves) == len(replies) == 1 and replies[0]["ok"] and len(moves[0]["positions"]) > 10
    assert topics["shokunin/sim/arm/state"] > 100
    with open(record, "rb") as stream:  # closed cleanly: its summary reads
        assert make_reader(stream).get_summary().statistics.message_count == len(messages)


def test_a_recording_that_cannot_be_written_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "long.yaml").write_text(TREE)
    journal = tmp_path / "run.jsonl"
    run = ["run", str(tmp_path / "long.yaml"), "--journal", str(journal)]
    for command in (run, ["drivers", "--listen", "tcp/127.0.0.1:0"]):
        done = subprocess.run(
            [sys.executable, "-m", "shokunin.cli", *command, "--record", str(tmp_path / "missing" / "run.mcap")],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2 and "cannot write the recording" in done.stderr + done.stdout, done.stderr
    assert journal.read_text() == ""  # opened, and nothing written to it
