"""The draw tree's pick recoveries on the simulated cell: a move refused with the hand in the tray,
a failure that comes again with nothing changed, and one that only reads the same (issue 39); a
pen that cannot be put back is not dropped by the next pick."""

import io
import json
from pathlib import Path

import pytest

from shokunin.actions.draw import pens
from shokunin.cell import Cell
from shokunin.faults import load_faults
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.skills.draw import drawing


def run_draw(tmp_path, faults: str):
    (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
    tree = load_tree("draw", {})
    cell = Cell.for_tree(tree, faults=load_faults(tmp_path / "faults.yaml") if faults else None, rate=None)
    log = tmp_path / "journal.jsonl"
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240, seed=0)
    return result, [json.loads(line) for line in Path(log).read_text().splitlines()]


def statuses(events, node: str, status: str) -> list[dict]:
    return [e for e in events if e["event"] == "status" and e["node"].endswith(node) and e["status"] == status]


@pytest.mark.slow
def test_a_refused_lift_with_the_pen_in_the_fingers_puts_it_back_and_picks_with_the_next_grasp(tmp_path):
    # moves 1 and 2 take the hand to the pre-grasp and in; the gripper closes; move 3, the lift, is refused
    result, events = run_draw(tmp_path, "  - {driver: arm, kind: reject, when: {count: 3}}\n")
    assert result.status == "SUCCESS", result.message
    assert events[-1]["coverage"] >= 0.95
    (regrasp,) = [e for e in events if e["event"] == "recovery"]  # one, not eight at one instant
    assert regrasp["kind"] == "regrasp" and "refused" in regrasp["cause"]["message"]
    (fault,) = [e for e in events if e["event"] == "fault"]
    held = statuses(events, "next grasp/Fallback/Inverter/HoldingPen", "SUCCESS")
    returned = statuses(events, "next grasp/Fallback/Sequence/ReturnPen", "SUCCESS")
    picked = statuses(events, "PickPen", "SUCCESS")
    assert held and held[0]["t"] >= fault["t"]  # the gripper's state says the pen is in the fingers
    assert returned[0]["t"] < picked[0]["t"]  # put back (out of the tray first), then picked with the next grasp
    assert not any("invalid_start" in e.get("message", "") for e in events)


@pytest.mark.slow
def test_a_stalled_arm_ends_the_regrasps_after_one_repeat_naming_the_failure(tmp_path):
    # from move 1 on the arm makes no progress: every pick fails the same way, the arm where it stood
    result, events = run_draw(tmp_path, "  - {driver: arm, kind: stall, when: {count: 1}}\n")
    assert result.status == "FAILURE"
    failed = statuses(events, "PickPen", "FAILURE")
    assert len(failed) == 2 and all("did not finish its trajectory" in e["message"] for e in failed), failed
    assert len([e for e in events if e["event"] == "recovery"]) == 1  # the first failure dropped its grasp
    assert "did not finish its trajectory" in result.message and "nothing changed" in result.message, result.message
    assert not statuses(events, "ReasonGrasps", "SUCCESS")[1:]  # and the grasps were not reasoned again


@pytest.mark.slow
def test_the_same_plan_failure_with_two_grasps_is_not_taken_for_nothing_changed(tmp_path, monkeypatch):
    # each grasp is picked, shown and put back, the arm home again: a change, though the message is the same
    plan, calls = drawing.stroke_motion, []

    def unreachable_with_the_first_two_grasps(*args, **kwargs):
        calls.append(1)
        if len(calls) <= 2:
            raise drawing.DrawingInfeasible("point 0 is out of reach")
        return plan(*args, **kwargs)

    monkeypatch.setattr(drawing, "stroke_motion", unreachable_with_the_first_two_grasps)
    result, events = run_draw(tmp_path, "")
    assert result.status == "SUCCESS", result.message
    regrasps = [e for e in events if e["event"] == "recovery"]
    assert len(regrasps) == 2 and all("point 0 is out of reach" in e["cause"]["message"] for e in regrasps), regrasps


@pytest.mark.slow
def test_a_pen_that_cannot_be_put_back_is_not_dropped_by_the_next_pick(tmp_path, monkeypatch):
    # no grasp can draw, and the pen cannot be put back (as after a slip that leaves the arm
    # where the planner's surface touches the pen): the next pick must not open the fingers
    def out_of_reach(*args, **kwargs):
        raise drawing.DrawingInfeasible("point 0 is out of reach")

    monkeypatch.setattr(drawing, "stroke_motion", out_of_reach)
    back_out = pens.back_out

    def stuck_with_a_pen(action, world, cancel, holding):
        if holding:
            raise RuntimeError("no plan starts where the arm stands (surface touches black)")
        return back_out(action, world, cancel, holding)

    monkeypatch.setattr(pens, "back_out", stuck_with_a_pen)
    result, events = run_draw(tmp_path, "")
    assert result.status == "FAILURE"
    picks = statuses(events, "PickPen", "FAILURE")
    assert picks and all("still holds the black pen" in e["message"] for e in picks), picks
    assert not any("closed on" in e.get("message", "") for e in events)
    assert "ReturnPen" in result.message and "surface touches black" in result.message, result.message
