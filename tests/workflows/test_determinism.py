"""One simulated clock: with ``--rate max`` two runs with the same seed, scene and faults write
the same journal, also with a CPU burner beside the second (the wall-clock figures aside), on
either engine (MuJoCo: one ``mj_step`` per clock step, whatever the machine's load), drawing or
scanning (a scan on MuJoCo merges ICP corrections, which repeat only rounded)."""

import json
import multiprocessing
import os
import subprocess
import sys
import time

import pytest

WALL_FIGURES = ("wall_s", "planning_s", "mapping_s", "completion_s", "decision_s", "seconds")  # the computer's clock
BACK = "faults:\n  - {driver: scene, kind: surface_offset, translation: [0, -0.003, 0], when: {stroke: 0, point: 0}}\n"
MUJOCO_PLATE = "cfp:0"  # reregistered twice on MuJoCo, then short of 0.95 after 10 captures
BOX_EDGE = ["--set", "scene=box", "--set", "origin=[0.0, 0.035, 0.05]", "--set", "size=0.04"]


def burn(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def journal(tmp_path, name, workflow, args):
    """The run's journal, its wall-clock figures left out (a figure event's value among them)."""
    log = tmp_path / f"{name}.jsonl"
    done = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "run", workflow, "--journal", str(log), *args],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,  # a scan writes its mesh here
    )
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert done.returncode == (0 if events[-1].get("status") == "SUCCESS" else 1), done.stdout + done.stderr
    wall = [e for e in events if e["event"] == "figure" and e["name"] in WALL_FIGURES]
    for event in wall:
        del event["value"]
    return [{k: v for k, v in event.items() if k not in WALL_FIGURES} for event in events]


@pytest.mark.slow
@pytest.mark.parametrize("case", ["draw", "fig3_21b", "mujoco", "mujoco_scan"])
def test_two_runs_write_the_same_journal_quiet_or_loaded(tmp_path, case):
    (tmp_path / "back.yaml").write_text(BACK)
    workflow, args = {
        "draw": ("draw", []),
        "fig3_21b": ("draw", [*BOX_EDGE, "--faults", str(tmp_path / "back.yaml")]),
        "mujoco": ("draw", ["--engine", "mujoco"]),
        "mujoco_scan": ("scan", ["--engine", "mujoco", "--set", f"plate={MUJOCO_PLATE}", "--set", "stop=coverage"]),
    }[case]
    quiet = journal(tmp_path, "quiet", workflow, args)
    burners = [multiprocessing.Process(target=burn, args=(900.0,), daemon=True) for _ in range(os.cpu_count() or 2)]
    for burner in burners:
        burner.start()
    try:
        loaded = journal(tmp_path, "loaded", workflow, args)
    finally:
        for burner in burners:
            burner.terminate()
            burner.join()
    assert quiet[0]["clock"] == "max" and quiet[-1]["event"] == "result"
    if workflow == "draw":
        assert quiet[-1]["status"] == "SUCCESS"
    if case in ("fig3_21b", "mujoco_scan"):
        assert any(e["event"] == "recovery" for e in quiet)  # the loop it proves runs the same way
    assert len(loaded) == len(quiet)
    for index, (a, b) in enumerate(zip(quiet, loaded, strict=True)):
        assert a == b, f"event {index} differs"
