"""A long-lived ``shokunin drivers`` process serves run after run flat: what a connected run
opens in the drivers' process (its transport, its shared-memory segments) goes with it."""

import io
import os
import subprocess
import sys
import time
from pathlib import Path

from support import tree_text

from shokunin.bus import free_endpoint
from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

THERE_AND_BACK = """\
Sequence:
  children:
    - MoveJoints: {goal: [0.3, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}
    - MoveJoints: {goal: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}
"""  # each run's moves are larger than zenoh's 3 kB threshold for sending through shared memory
SETTLE_S = 60.0  # patience for the drivers to close a finished run's transport (a loaded machine)


def held(pid: int) -> tuple[int, int]:
    """The process's open FDs and its mapped zenoh shared-memory segments, once it holds no
    socket but its listener (the last run's transport closed)."""
    end = time.monotonic() + SETTLE_S
    while True:
        links = []
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                links.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
            except FileNotFoundError:  # closed meanwhile
                pass
        if sum(link.startswith("socket:") for link in links) <= 1 or time.monotonic() > end:
            break
        time.sleep(0.05)
    maps = Path(f"/proc/{pid}/maps").read_text().splitlines()
    segments = {line.split()[-1] for line in maps if line.endswith(".zenoh") and "/dev/shm/" in line}
    return len(links), len(segments)


def test_the_drivers_hold_no_more_fds_or_shared_memory_after_20_connected_runs(tmp_path):
    endpoint = free_endpoint()
    drivers = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint, "--rate", "10"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving" in drivers.stdout.readline()
        path = tmp_path / "there-and-back.yaml"
        path.write_text(tree_text(THERE_AND_BACK))
        tree = load_tree(path)
        counts = []
        for _ in range(20):
            result = run_tree(tree, resources=Cell.for_tree(tree, connect=(endpoint,)), stream=io.StringIO())
            assert result.exit_code == 0, result.message
            counts.append(held(drivers.pid))
        (fds, segments), (fds_20, segments_20) = counts[1], counts[-1]  # after a warm-up run, after the 20th
        assert fds_20 <= fds and segments_20 <= segments, f"(FDs, shared-memory segments) after each run: {counts}"
    finally:
        drivers.terminate()
        drivers.wait(30.0)
