"""How fast the cell fails closed: a lost driver ends the run, a stop wins over a large move,
SIGTERM ends a tick that never returns; and how long large trees take to validate.

    python bench/safety.py [--losses 5] [--stops 20] [--runs 20]

- ``lost_to_exit_s`` (p99 of ``--losses`` runs; goal < 1 s): ``shokunin drivers`` in a process of
  its own is SIGKILLed in the middle of a MoveJoints run with ``--connect``; from the kill until
  ``run_tree`` has returned (exit 3).
- ``step_raise_to_exit_s`` (p99 of ``--losses`` runs; goal < 1 s): an embedded simulated driver
  whose step raises (the F/T sensor's, 1 s into a move paced at real time); from the raise until
  ``run_tree`` has returned (exit 3, ``driver lost: ft (RuntimeError: …)``).
- ``drivers_fd_growth``, ``drivers_rss_growth_mb`` (goals 0, < 10 MB): one ``shokunin drivers``
  process serves ``--runs`` runs with ``--connect`` of a MoveJoints there and back, after a
  warm-up run; its open FDs and its VmRSS after the last, less after the warm-up.
- ``stop_latency_s`` (p99; goal < 50 ms): a ``stop`` sent while a move of 35,000 points (1.6 MB)
  is being received and checked, from sending it until the arm's state shows it standing, against
  ``stop_idle_s``, the same stop with nothing else in flight (``stop_ratio``).
- ``sigterm_to_exit_s`` (goal < 3 s): SIGTERM to ``shokunin run`` during a tick of a billion
  cycles, until the process has exited.
- ``halt_s_draw``, ``halt_s_scan``, ``halt_s_bend`` (goals < 1 s): SIGTERM to ``shokunin run
  draw|scan|bend`` (embedded drivers) while it plans, until the process has exited (exit 143):
  the draw reasoning its common grasps, the scan its next view, the bend planning a helix
  (Algorithm 4's refinement, half a minute of it, then the orders).
- ``validate_1mb_s``, ``validate_5mb_s`` (goals < 1 s, < 5 s): loading a tree file of that size
  (a Sequence of Log leaves).
- ``rtt_ratio_secure`` (goal <= 1.3): the median round trip of a small command over a session
  with mutual TLS, passwords and access control (``shokunin certs``' files), against the same
  over plain TCP (``rtt_plain_s``, ``rtt_secure_s``), ``--requests`` of each, alternating.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from report import report

from shokunin.bus import BusClient, DriverEndpoint, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.drivers.host import DriverHost
from shokunin.pki import make_cell_keys
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.security import load_security

HOME = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]
CLI = [sys.executable, "-m", "shokunin.cli"]


def p99(values: list[float]) -> float:
    return round(float(np.percentile(values, 99)), 4)


def lost_to_exit(folder: Path) -> float:
    endpoint = free_endpoint()
    drivers = subprocess.Popen([*CLI, "drivers", "--listen", endpoint], stdout=subprocess.PIPE, text=True)
    drivers.stdout.readline()  # serving
    tree_file = folder / "move.yaml"
    tree_file.write_text("tree: move\nroot: {MoveJoints: {goal: [1.5, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 0.3}}\n")
    watcher = BusClient(open_session(connect=[endpoint]))
    killed: list[float] = []

    def kill_mid_motion() -> None:
        while not ((state := watcher.state("arm")) and state.message["moving"]):
            time.sleep(0.005)
        time.sleep(0.3)
        killed.append(time.monotonic())
        drivers.send_signal(signal.SIGKILL)

    threading.Thread(target=kill_mid_motion, daemon=True).start()
    tree = load_tree(tree_file)
    result = run_tree(tree, resources=Cell.for_tree(tree, connect=(endpoint,)), stream=io.StringIO())
    ended = time.monotonic()
    drivers.wait()
    watcher.close()
    assert result.exit_code == 3, result.message
    return ended - killed[0]


def step_raise_to_exit(folder: Path) -> float:
    """An embedded run of a long move, paced at real time; the F/T sensor's step raises 1 s in:
    from the raise until ``run_tree`` has returned (exit 3, naming ft)."""
    from shokunin.drivers.ft import SimFT

    raised: list[float] = []
    tick = SimFT._tick

    def failing(self, period: float) -> None:
        if self.sim_time >= 1.0:
            raised.append(time.monotonic())
            raise RuntimeError("a broken contact model")
        tick(self, period)

    tree_file = folder / "move.yaml"
    tree_file.write_text("tree: move\nroot: {MoveJoints: {goal: [1.5, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 0.1}}\n")
    tree = load_tree(tree_file)
    SimFT._tick = failing
    try:
        result = run_tree(tree, resources=Cell.for_tree(tree, rate=1.0), stream=io.StringIO())
    finally:
        SimFT._tick = tick
    ended = time.monotonic()
    assert result.exit_code == 3 and "driver lost: ft (RuntimeError" in result.message, result.message
    return ended - raised[0]


THERE_AND_BACK = """tree: there-and-back
root:
  Sequence:
    children:
      - MoveJoints: {goal: [0.3, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}
      - MoveJoints: {goal: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0], speed: 1.0}
"""


def held(pid: int) -> tuple[int, float]:
    """A process's open FDs and VmRSS (MB), once it holds no socket but its listener (the last
    run's transport closed; a minute at most)."""
    end = time.monotonic() + 60.0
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
    status = Path(f"/proc/{pid}/status").read_text()
    rss_kib = int(next(line for line in status.splitlines() if line.startswith("VmRSS:")).split()[1])
    return len(links), rss_kib * 1024 / 1e6


def drivers_growth(folder: Path, runs: int) -> tuple[int, float]:
    """What ``runs`` connected runs, after a warm-up run, leave in the drivers' process: FDs, MB."""
    endpoint = free_endpoint()
    drivers = subprocess.Popen([*CLI, "drivers", "--listen", endpoint, "--rate", "10"], stdout=subprocess.PIPE)
    drivers.stdout.readline()  # serving
    tree_file = folder / "there-and-back.yaml"
    tree_file.write_text(THERE_AND_BACK)
    tree = load_tree(tree_file)

    def run() -> None:
        result = run_tree(tree, resources=Cell.for_tree(tree, connect=(endpoint,)), stream=io.StringIO())
        assert result.exit_code == 0, result.message

    run()  # the warm-up
    fds, rss = held(drivers.pid)
    for _ in range(runs):
        run()
    fds_last, rss_last = held(drivers.pid)
    drivers.terminate()
    drivers.wait()
    return fds_last - fds, rss_last - rss


def ask(session, command: str, payload: str) -> None:
    list(session.get(f"shokunin/sim/arm/{command}", payload=payload, timeout=10.0))


def stop_latency(client: BusClient, large: str | None) -> float:
    """From sending a stop (while ``large`` is being sent, if given) until the state shows the arm standing."""
    sender = threading.Thread(target=ask, args=(client.session, "move", large)) if large else None
    if sender is not None:
        sender.start()
        time.sleep(0.002)
    sent = time.monotonic()
    ask(client.session, "stop", "{}")
    while True:
        state = client.state("arm")
        if state is not None and state.received > sent and not state.message["moving"]:
            break
        time.sleep(0.0005)
    latency = time.monotonic() - sent
    if sender is not None:
        sender.join()
    ask(client.session, "stop", "{}")  # the large move stands still at HOME: nothing to undo
    return latency


def sigterm_to_exit(folder: Path) -> float:
    tree = folder / "never.yaml"
    tree.write_text("tree: never\nroot: {Repeat: {num_cycles: 1000000000, child: AlwaysSuccess}}\n")
    process = subprocess.Popen([*CLI, "run", str(tree)], stdout=subprocess.PIPE, text=True)
    process.stdout.readline()  # running tree
    time.sleep(0.5)
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)
    process.communicate(timeout=60)
    return time.monotonic() - sent


HALTS = {  # workflow -> the planning node the SIGTERM comes in, how long after it started, the run's --set
    "draw": ("ReasonGrasps", 0.1, []),
    "scan": ("NextConfiguration", 0.2, []),
    "bend": ("PlanBending", 1.0, ["--set", "shape=helix"]),
}


def halt_during_planning(folder: Path, workflow: str) -> float:
    """SIGTERM to ``shokunin run WORKFLOW`` once its journal shows the planning node RUNNING (and
    a moment more): seconds from the signal until the process has exited."""
    node, after_s, sets = HALTS[workflow]
    journal = folder / f"halt-{workflow}.jsonl"
    journal.unlink(missing_ok=True)
    process = subprocess.Popen([*CLI, "run", workflow, "--journal", str(journal), *sets], stdout=subprocess.DEVNULL)
    read = 0  # characters of the journal's whole lines looked at
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"{workflow} ended (exit {process.returncode}) before {node} ran")
        text = journal.read_text() if journal.exists() else ""
        whole = text[: text.rfind("\n") + 1]
        events = [json.loads(line) for line in whole[read:].splitlines()]
        read = len(whole)
        if any(e["event"] == "status" and e["status"] == "RUNNING" and e["node"].endswith("/" + node) for e in events):
            break
        time.sleep(0.005)
    time.sleep(after_s)
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)
    code = process.wait(timeout=60)
    took = time.monotonic() - sent
    assert code == 128 + signal.SIGTERM, f"{workflow}: exit {code}, {journal.read_text().splitlines()[-1:]}"
    return took


def validate_time(folder: Path, megabytes: float) -> float:
    leaf = '    - Log: {message: "a line of the tree, long enough to weigh something"}\n'
    count = int(megabytes * 1e6 / len(leaf))
    path = folder / f"big{megabytes:g}.yaml"
    path.write_text("tree: big\nroot:\n  Sequence:\n   children:\n" + leaf.replace("    -", "   -") * count)
    start = time.perf_counter()
    load_tree(path)
    return time.perf_counter() - start


def round_trips(folder: Path, requests: int) -> tuple[float, float]:
    """Median seconds of an echo command over plain TCP and over the secured bus, alternating."""
    keys = make_cell_keys(folder / "keys")
    pairs = []
    for scheme, drivers, runner in [("tcp", None, None), ("tls", "drivers.yaml", "runner.yaml")]:
        endpoint = free_endpoint().replace("tcp/127.0.0.1", f"{scheme}/localhost")
        server = open_session(listen=[endpoint], security=drivers and load_security(keys / drivers))
        client = BusClient(open_session(connect=[endpoint], security=runner and load_security(keys / runner)))
        driver = DriverEndpoint(server, "arm", {"echo": lambda request: {"echo": request["q"]}})
        client.wait_alive("arm", 10.0)
        pairs.append((server, driver, client))
    message = {"q": HOME}
    times: list[list[float]] = [[], []]
    for index in range(requests + 100):  # the first 100 warm up
        for (_, _, client), spent in zip(pairs, times, strict=True):
            start = time.perf_counter()
            client.request("arm", "echo", message)
            if index >= 100:
                spent.append(time.perf_counter() - start)
    for server, driver, client in pairs:
        client.close()
        client.session.close()
        driver.close()
        server.close()
    return float(np.median(times[0])), float(np.median(times[1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--losses", type=int, default=5)
    parser.add_argument("--stops", type=int, default=20)
    parser.add_argument("--requests", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    result: dict[str, float | None] = {}
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        result["lost_to_exit_s"] = p99([lost_to_exit(folder) for _ in range(args.losses)])
        result["step_raise_to_exit_s"] = p99([step_raise_to_exit(folder) for _ in range(args.losses)])
        fds, rss = drivers_growth(folder, args.runs)
        result["drivers_fd_growth"], result["drivers_rss_growth_mb"] = fds, round(rss, 1)

        endpoint = free_endpoint()
        host = DriverHost([endpoint])
        client = BusClient(open_session(connect=[endpoint]))
        client.wait_alive("arm", 5.0)
        client.state("arm")
        rows = 35_000
        large = json.dumps({"times": [i * 0.008 for i in range(rows)], "positions": [HOME] * rows})
        idle, loaded = [], []
        for _ in range(args.stops):  # alternating, so both see the same machine
            idle.append(stop_latency(client, None))
            loaded.append(stop_latency(client, large))
        client.close()
        client.session.close()
        host.close()
        result["stop_idle_s"], result["stop_latency_s"] = p99(idle), p99(loaded)
        result["stop_ratio"] = round(result["stop_latency_s"] / result["stop_idle_s"], 2)

        result["sigterm_to_exit_s"] = round(sigterm_to_exit(folder), 3)
        for workflow in HALTS:
            result[f"halt_s_{workflow}"] = round(halt_during_planning(folder, workflow), 3)
        result["validate_1mb_s"] = round(validate_time(folder, 1.0), 3)
        result["validate_5mb_s"] = round(validate_time(folder, 5.0), 3)
        plain, secure = round_trips(folder, args.requests)
    result["rtt_plain_s"], result["rtt_secure_s"] = round(plain, 6), round(secure, 6)
    result["rtt_ratio_secure"] = round(secure / plain, 2)
    report(result)
    sys.stdout.flush()
    os._exit(0)  # the killed drivers' sessions may leave zenoh threads behind


if __name__ == "__main__":
    main()
