"""The simulated clock: how much faster than real time the draw tree runs with ``--rate max``,
whether two runs give the same journal with and without a CPU burner beside them, and the test
suite's wall time quiet and loaded.

    python bench/simclock.py [--suite]

- ``draw_sim_speedup`` (goal >= 10): the draw tree's simulated seconds per wall second of the
  run, its computation left out (the planning and mapping seconds it reports, which the
  simulation does not count); ``draw_sim_per_wall`` counts it in.
- ``identical_journals``: ``shokunin run draw`` and the Fig. 3.21(b) draw (the box 3 mm back,
  search-lift), each twice with the same seed, the second time beside a CPU burner (a busy
  loop on every core): the journals are equal, the wall-clock figures (``wall_s``,
  ``planning_s``, ``mapping_s``) left out.
- ``suite_quiet_s``, ``suite_loaded_s`` (with ``--suite``; goal < 240 s quiet): ``python -m
  pytest -q``, alone and beside the burner.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import report

CLI = [sys.executable, "-m", "shokunin.cli"]
WALL_FIGURES = ("wall_s", "planning_s", "mapping_s")  # measured on the computer's clock, not the simulation's
BOX_EDGE = ["--set", "scene=box", "--set", "origin=[0.0, 0.035, 0.05]", "--set", "size=0.04"]
BACK = "faults:\n  - {driver: scene, kind: surface_offset, translation: [0, -0.003, 0], when: {stroke: 0, point: 0}}\n"


def burn(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


class Burner:
    """A busy loop on every core while the block runs (bounded, should the bench die)."""

    def __enter__(self):
        self.processes = [
            multiprocessing.Process(target=burn, args=(1800.0,), daemon=True) for _ in range(os.cpu_count() or 2)
        ]
        for process in self.processes:
            process.start()
        return self

    def __exit__(self, *_):
        for process in self.processes:
            process.terminate()
            process.join()


def draw(folder: Path, name: str, args: list[str]) -> list[dict]:
    journal = folder / f"{name}.jsonl"
    subprocess.run([*CLI, "run", "draw", "--journal", str(journal), *args], check=True, capture_output=True)
    return [json.loads(line) for line in journal.read_text().splitlines()]


def without_wall_figures(events: list[dict]) -> list[dict]:
    return [{k: v for k, v in event.items() if k not in WALL_FIGURES} for event in events]


def first_difference(a: list[dict], b: list[dict]) -> str:
    for index, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"event {index}: {x} != {y}"
    return f"{len(a)} events against {len(b)}"


def suite_seconds() -> float:
    start = time.monotonic()
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider"], check=True)
    return time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", action="store_true", help="also time the test suite, quiet and loaded")
    args = parser.parse_args()
    result: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        (folder / "back.yaml").write_text(BACK)
        cases = {"draw": [], "fig3_21b": [*BOX_EDGE, "--faults", str(folder / "back.yaml")]}
        same = True
        for name, case in cases.items():
            quiet = draw(folder, f"{name}-quiet", case)
            with Burner():
                loaded = draw(folder, f"{name}-loaded", case)
            if without_wall_figures(quiet) != without_wall_figures(loaded):
                same = False
                print(f"{name}: the journals differ at {first_difference(quiet, loaded)}")
            if name == "draw":
                end = quiet[-1]
                computing = sum(end.get(figure, 0.0) for figure in ("planning_s", "mapping_s"))
                result["draw_sim_s"], result["draw_wall_s"] = end["duration_s"], end["wall_s"]
                result["draw_computing_s"] = round(computing, 3)
                result["draw_sim_per_wall"] = round(end["duration_s"] / end["wall_s"], 2)
                result["draw_sim_speedup"] = round(end["duration_s"] / (end["wall_s"] - computing), 2)
        result["identical_journals"] = same
    result["suite_quiet_s"] = round(suite_seconds(), 1) if args.suite else None
    if args.suite:
        with Burner():
            result["suite_loaded_s"] = round(suite_seconds(), 1)
    else:
        result["suite_loaded_s"] = None
    report(result)


if __name__ == "__main__":
    main()
