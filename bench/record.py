"""What recording a run as MCAP (``--record``) and following it live (``--live``) cost, side by
side with neither.

    python bench/record.py [--rounds R]

- The draw tree on its embedded simulated cell (lockstep, ``--rate max``), run in alternating
  rounds plain, recorded and followed live: the ratios of the median wall times, and the
  recording's bytes per second of the run's (simulated) time.
- The bus round trip of a command (the arm's ``stop``, answered at once) from a plain client, in
  alternating blocks without the client's bus tapped, tapped into a recording and into a live
  view: p50 and p99.
- ``shokunin report`` of a recorded draw run, and of a long one (SHOKUNINROBOT, a pen a
  letter, at 3 mm/s: over five simulated minutes): seconds to load the recording and build the page.
- The 1,000-node tree of ``bench/tick.py``, every node's status changes journaled, without and
  with a recording beside the journal, and with a live view (no page open): the ratios of the
  per-tick medians.

Goals: recording costs under 10 % of a draw run's wall time and keeps the bus round trip within
1.2× of not recording; the report of a five-minute run builds in under 5 s. RESULT:
``record_overhead_ratio`` (draw wall time, recorded / not), ``live_overhead_ratio`` (followed
live, no page open), ``bus_rtt_ratio_p50``, ``bus_rtt_ratio_p99`` (recorded / not),
``bus_rtt_ratio_live_p50``, ``bus_rtt_ratio_live_p99``, ``tick_ratio_recorded``,
``tick_ratio_live``, ``mcap_bytes_per_s``, ``report_s`` (the long run's report),
``long_run_s`` (its simulated seconds).
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import py_trees
from tick import per_tick_s, yaml_tree

from shokunin.bus import BusClient, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.drivers.host import DriverHost
from shokunin.live import LiveView
from shokunin.recording import Recording
from shokunin.report import load_run, render
from shokunin.runtime.build import build
from shokunin.runtime.context import RunContext
from shokunin.runtime.journal import Journal
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

LONG_DRAWING = {"drawing": "text:SHOKUNINROBOT", "speed": 0.003}  # a pen a letter, slowly: over five minutes


def draw_run(folder: Path, record: bool, live: bool = False, **params) -> tuple[float, float, int]:
    """One draw run (recorded, or followed live with no page open): its wall seconds, its
    simulated seconds and the recording's bytes (``draw.mcap``, or ``long.mcap`` with ``params``)."""
    spec = load_tree("draw", params)
    path = folder / ("long.mcap" if params else "draw.mcap")
    start = time.perf_counter()
    result = run_tree(
        spec,
        journal_path=str(folder / "draw.jsonl"),  # one journal, appended run after run
        record_path=str(path) if record else None,
        live_port=0 if live else None,
        stream=io.StringIO(),
        resources=Cell.for_tree(spec, rate=None),
    )
    wall = time.perf_counter() - start
    if result.status != "SUCCESS":
        raise RuntimeError(f"the draw run ended {result.status}: {result.message}")
    return wall, result.duration_s, path.stat().st_size if record else 0


def bus_round_trips(folder: Path, count: int, rounds: int) -> dict[str, list[float]]:
    """Round trips (s) of the arm's ``stop``, in alternating blocks of ``count`` without the
    client's bus tapped, tapped into a recording and tapped into a live view (no page open)."""
    endpoint = free_endpoint()
    host = DriverHost([endpoint])
    session = open_session(connect=[endpoint])
    client = BusClient(session)
    recording = Recording(folder / "bus.mcap", time.monotonic)
    live = LiveView(0, time.monotonic)
    sinks = {"plain": None, "recorded": recording.message, "live": live.message}
    tapped = {"sink": None}
    client.tap(lambda key, message: tapped["sink"](key, message) if tapped["sink"] else None)
    times: dict[str, list[float]] = {name: [] for name in sinks}
    try:
        if not client.wait_alive("arm", 10.0):
            raise RuntimeError("the arm driver did not come up")
        for _ in range(20):  # warm up
            client.request("arm", "stop")
        for _ in range(rounds):
            for name in times:
                tapped["sink"] = sinks[name]
                for _ in range(count):
                    start = time.perf_counter()
                    client.request("arm", "stop")
                    times[name].append(time.perf_counter() - start)
    finally:
        recording.close()
        live.close()
        client.close()
        session.close()
        host.close()
    return times


def report_seconds(path: Path) -> tuple[float, float]:
    """Seconds to load a recording and build its report, and the page's megabytes."""
    start = time.perf_counter()
    page = render(load_run(path))
    return time.perf_counter() - start, len(page) / 1e6


def tick_costs(folder: Path, ticks: int, rounds: int) -> dict[str, float]:
    """The median per-tick seconds of the 1,000-node tree journaled, without and with a
    recording, and with a live view (no page open)."""
    path = folder / "tick.yaml"
    path.write_text(yaml_tree())
    spec = load_tree(path)
    journal = Journal(folder / "tick.jsonl")
    recording = Recording(folder / "tick.mcap", time.monotonic)
    live = LiveView(0, time.monotonic)
    trees = {}
    for name, sinks in (
        ("journal", [journal.write]),
        ("journal+recording", [journal.write, recording.event]),
        ("journal+live", [journal.write, live.event]),
    ):
        context = RunContext()

        def status(node, state, sinks=sinks):
            for sink in sinks:
                sink("status", node=node.path, status=state.name)

        context.status_listeners.append(status)
        trees[name] = py_trees.trees.BehaviourTree(build(spec, context))
    for tree in trees.values():
        per_tick_s(tree, 20)
    per_round: dict[str, list[float]] = {name: [] for name in trees}
    for _ in range(rounds):
        for name, tree in trees.items():
            per_round[name].append(per_tick_s(tree, ticks))
    journal.close()
    recording.close()
    live.close()
    return {name: statistics.median(times) for name, times in per_round.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5, help="draw runs of each kind, alternating")
    args = parser.parse_args()
    result: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        walls: dict[str, list[float]] = {"plain": [], "recorded": [], "live": []}
        rates = []
        for _ in range(args.rounds):
            for kind in walls:
                wall, simulated, size = draw_run(folder, kind == "recorded", kind == "live")
                walls[kind].append(wall)
                if kind == "recorded":
                    rates.append(size / simulated)
        seconds, size = report_seconds(folder / "draw.mcap")  # the last recorded run's
        print(f"the report of a draw run ({simulated:.0f} simulated s): {seconds:.2f} s, {size:.1f} MB")
        _, long_s, long_bytes = draw_run(folder, True, **LONG_DRAWING)
        seconds, size = report_seconds(folder / "long.mcap")
        result["report_s"], result["long_run_s"] = round(seconds, 3), round(long_s, 1)
        print(
            f"the report of a long draw run ({long_s:.0f} simulated s, {long_bytes / 1e6:.0f} MB recorded):"
            f" {seconds:.2f} s, {size:.1f} MB (goal < 5 s for a five-minute run)"
        )
        plain, recorded, live = (statistics.median(walls[kind]) for kind in ("plain", "recorded", "live"))
        result["record_overhead_ratio"] = round(recorded / plain, 3)
        result["live_overhead_ratio"] = round(live / plain, 3)
        result["mcap_bytes_per_s"] = round(statistics.median(rates))
        print(
            f"draw run, wall s (median of {args.rounds}): {plain:.2f} without, {recorded:.2f} recorded"
            f" -> {recorded / plain:.3f} (goal < 1.10); {result['mcap_bytes_per_s'] / 1e3:.0f} kB a simulated second"
        )
        print(f"draw run followed live (no page open): {live:.2f} s -> {result['live_overhead_ratio']:.3f}")

        trips = bus_round_trips(folder, 200, 5)
        p50 = {name: float(np.percentile(t, 50)) for name, t in trips.items()}
        p99 = {name: float(np.percentile(t, 99)) for name, t in trips.items()}
        result["bus_rtt_ratio_p50"] = round(p50["recorded"] / p50["plain"], 3)
        result["bus_rtt_ratio_p99"] = round(p99["recorded"] / p99["plain"], 3)
        result["bus_rtt_ratio_live_p50"] = round(p50["live"] / p50["plain"], 3)
        result["bus_rtt_ratio_live_p99"] = round(p99["live"] / p99["plain"], 3)
        plain_ms, recorded_ms, live_ms = (
            f"{p50[n] * 1e3:.2f} / {p99[n] * 1e3:.2f}" for n in ("plain", "recorded", "live")
        )
        print(
            f"bus round trip of arm/stop, p50 / p99 ms: {plain_ms} without, {recorded_ms} recorded"
            f" -> p50 {result['bus_rtt_ratio_p50']:.3f}, p99 {result['bus_rtt_ratio_p99']:.3f} (goal <= 1.2);"
            f" {live_ms} followed live -> p50 {result['bus_rtt_ratio_live_p50']:.3f},"
            f" p99 {result['bus_rtt_ratio_live_p99']:.3f}"
        )

        ticks = tick_costs(folder, 100, 5)
        result["tick_ratio_recorded"] = round(ticks["journal+recording"] / ticks["journal"], 3)
        result["tick_ratio_live"] = round(ticks["journal+live"] / ticks["journal"], 3)
        print(
            f"1,000-node tree, per tick ms: {ticks['journal'] * 1e3:.3f} journaled,"
            f" {ticks['journal+recording'] * 1e3:.3f} and recorded -> {result['tick_ratio_recorded']:.3f},"
            f" {ticks['journal+live'] * 1e3:.3f} and followed live -> {result['tick_ratio_live']:.3f}"
        )
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
