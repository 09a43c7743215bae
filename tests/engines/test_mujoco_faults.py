"""The device faults that make sense on MuJoCo act there as on the native cell (docs/faults.md):
they are the drivers' (a refused or crashed arm, a dropped or noisy capture, a stalled arm, a
lost reply on the bus), whatever physics moves the cell. One draw with the recoverable ones
together recovers from each, as natively; a crash ends the run naming the device."""

import io
import json

import pytest

from shokunin.cell import Cell
from shokunin.faults import load_faults
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import RunStatus, run_tree

RECOVERABLE = """faults:
  - {driver: camera, kind: drop, when: {capture: 1}}
  - {driver: camera, kind: noise, when: {capture: 2}, sigma_m: 0.0005, outliers: 0.005}
  - {driver: arm, kind: reject, when: {count: 3}}
  - {driver: arm, kind: stall, when: {count: 6}, duration_s: 0.5}
  - {driver: ft, kind: noise, when: {stroke: 0, point: 10}, force_n: 0.5, duration_s: 1.0}
  - {driver: bus, kind: delay, when: {count: 20}, seconds: 0.05, duration_s: 0.5}
"""


def run_draw(tmp_path, faults: str, engine: str):
    (tmp_path / "faults.yaml").write_text(faults)
    tree = load_tree("draw", {})
    cell = Cell.for_tree(tree, faults=load_faults(tmp_path / "faults.yaml"), rate=None, engine=engine)
    log = tmp_path / f"{engine}.jsonl"
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240, seed=0)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["native", "mujoco"])
def test_the_recoverable_device_faults_are_recovered_from_on_either_engine(tmp_path, engine):
    result, events = run_draw(tmp_path, RECOVERABLE, engine)
    assert result.status == "SUCCESS", result.message
    fired = sorted((e["driver"], e["kind"]) for e in events if e["event"] == "fault")
    assert fired == [
        ("arm", "reject"),
        ("arm", "stall"),
        ("bus", "delay"),
        ("camera", "drop"),
        ("camera", "noise"),
        ("ft", "noise"),
    ]
    (regrasp,) = [e for e in events if e["event"] == "recovery"]  # the refused lift: the next grasp
    assert regrasp["kind"] == "regrasp" and "refused" in regrasp["cause"]["message"]
    assert events[-1]["coverage"] >= 0.95


@pytest.mark.parametrize("device", ["arm", "camera"])
def test_a_crashed_device_ends_the_run_on_mujoco_naming_it(tmp_path, device):
    when = "count: 1" if device == "arm" else "capture: 1"
    result, events = run_draw(tmp_path, f"faults:\n  - {{driver: {device}, kind: crash, when: {{{when}}}}}\n", "mujoco")
    assert result.status == RunStatus.FAULT and device in result.message, result.message
