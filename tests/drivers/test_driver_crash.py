"""A simulated driver whose step raises, or the simulation's clock itself, is a lost device: the run
ends at once with exit 3, naming the driver and what it raised."""

import io
import json

import pytest
from support import eventually, tree_text

from shokunin.cell import Cell
from shokunin.runtime import clock as clock_module
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

FAILS_AT_S = 1.0  # simulated: while the tree works with every driver of the bend cell stepping
ROOT = """
Sequence:
  children:
    - SetBlackboard: {output_key: figures, value: {}}
    - HomeBender
    - CaptureWire: {cloud: '{cloud}', at: '{at}'}
    - Wait: {seconds: 20.0}
"""


def run_bend_cell(tmp_path):
    tree = tmp_path / "t.yaml"
    tree.write_text(tree_text(ROOT, "params: {scene: bend}\n"))
    spec = load_tree(tree)
    log = tmp_path / "j.jsonl"
    result = run_tree(spec, journal_path=str(log), resources=Cell.for_tree(spec), stream=io.StringIO(), timeout_s=60)
    return result, [json.loads(line) for line in log.read_text().splitlines()]


@pytest.mark.parametrize("device", ["arm", "gripper", "ft", "camera", "bender"])
def test_a_driver_whose_step_raises_ends_the_run_naming_it(tmp_path, monkeypatch, device):
    every = clock_module.SimClock.every

    def every_failing(self, period_s, step, name=""):
        def failing(dt):
            if self.now() >= FAILS_AT_S:
                raise RuntimeError(f"injected into {name}")
            step(dt)

        every(self, period_s, failing if name == device else step, name)

    monkeypatch.setattr(clock_module.SimClock, "every", every_failing)
    result, events = run_bend_cell(tmp_path)
    assert result.exit_code == 3, result.message
    assert result.message.startswith(f"driver lost: {device} (RuntimeError: injected into {device})"), result.message
    assert FAILS_AT_S <= result.duration_s < FAILS_AT_S + 1.0  # the next tick ends it, not the Wait
    assert events[-1]["event"] == "result" and device in events[-1]["lost"]


def test_the_clock_whose_loop_raises_ends_the_run(tmp_path, monkeypatch):
    step = clock_module.SimClock._step

    def failing(self):
        if self.now() >= FAILS_AT_S:
            raise ZeroDivisionError("in the loop")
        step(self)

    monkeypatch.setattr(clock_module.SimClock, "_step", failing)
    result, events = run_bend_cell(tmp_path)
    assert result.exit_code == 3
    assert result.message.startswith("driver lost: sim-clock (ZeroDivisionError: in the loop)"), result.message
    assert result.duration_s < FAILS_AT_S + 1.0  # the clock stopped: nothing waits for it for ever
    assert events[-1]["event"] == "result" and "sim-clock" in events[-1]["lost"]


def test_drivers_served_apart_withdraw_the_one_whose_step_raised(monkeypatch):
    """`shokunin drivers`: the failed driver leaves the bus (its clients see it lost), the others stay."""
    from shokunin.bus import BusClient, free_endpoint, open_session
    from shokunin.drivers.ft import SimFT
    from shokunin.drivers.host import DriverHost

    def failing(self, period):
        raise ValueError("a broken contact model")

    monkeypatch.setattr(SimFT, "_tick", failing)
    endpoint = free_endpoint()
    host = DriverHost([endpoint], rate=4.0)
    client = BusClient(open_session(connect=[endpoint]))
    try:
        assert client.wait_alive("arm", 5.0)
        assert eventually(lambda: not client.alive("ft"))  # the bus tells, in its own time
        assert host.failures == [("ft", "ValueError: a broken contact model")]
        assert not client.alive("ft") and client.alive("arm")
    finally:
        client.close()
        client.session.close()
        host.close()
