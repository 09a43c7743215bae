"""Async actions run off the tick thread, stop when halted, and turn exceptions into FAILURE."""

import time

from py_trees.common import Status
from support import Harness, SlowWork, tree_text


def test_async_action_returns_running_then_writes_its_outputs(tmp_path):
    h = Harness(tree_text("SlowWork: {seconds: 0.05, doubled: '{d}'}"), tmp_path)
    assert h.tick() == Status.RUNNING
    assert h.tick_until_done() == Status.SUCCESS
    assert h.blackboard["d"] == 0.1


def test_halt_returns_only_after_the_work_has_stopped(tmp_path):
    h = Harness(tree_text("SlowWork: {seconds: 30}"), tmp_path)
    assert h.tick() == Status.RUNNING
    time.sleep(0.05)
    assert "SlowWork" in SlowWork.active
    started = time.monotonic()
    h.root.stop(Status.INVALID)
    assert "SlowWork" not in SlowWork.active  # work (and its cleanup) finished before halt returned
    assert time.monotonic() - started < 2.0  # promptly: the work was cancelled, not waited out
    assert h.root.status == Status.INVALID


def test_reactive_condition_halts_async_work_in_the_same_tick(tmp_path):
    h = Harness(
        tree_text("""
        ReactiveSequence:
          children:
            - Compare: {key: go, op: "==", value: true}
            - SlowWork: {name: plan, seconds: 30}
        """),
        tmp_path,
    )
    h.blackboard["go"] = True
    h.tick()
    time.sleep(0.05)
    assert "ReactiveSequence/plan" in SlowWork.active
    h.blackboard["go"] = False
    assert h.tick() == Status.FAILURE
    assert "ReactiveSequence/plan" not in SlowWork.active


def test_an_exception_in_the_work_is_failure_with_its_message(tmp_path):
    h = Harness(tree_text("SlowWork: {seconds: 0.01, fail: true}"), tmp_path)
    assert h.tick_until_done() == Status.FAILURE
    assert h.root.feedback_message == "RuntimeError: planner exploded"


def test_async_action_runs_again_after_finishing(tmp_path):
    h = Harness(
        tree_text("""
        Repeat:
          num_cycles: 2
          child: {SlowWork: {seconds: 0.01}}
        """),
        tmp_path,
    )
    assert h.tick_until_done() == Status.SUCCESS
    assert h.events.count(("Repeat/SlowWork", "SUCCESS")) == 2


def test_a_worker_that_ignored_a_halt_cannot_finish_the_next_run(tmp_path, monkeypatch):
    monkeypatch.setattr(SlowWork, "HALT_TIMEOUT_S", 0.05)
    h = Harness(tree_text("SlowWork: {seconds: '{s}', ignore_cancel: '{deaf}'}"), tmp_path)
    h.blackboard.update(s=0.3, deaf=True)
    h.tick()
    h.root.stop(Status.INVALID)  # the work goes on, deaf; halt gives up after 0.05 s and says so
    assert h.journal == [("error", {"node": "SlowWork", "message": "work still running 0.05 s after halt"})]
    h.blackboard.update(s=5.0, deaf=False)
    assert h.tick() == Status.RUNNING
    time.sleep(0.5)  # the deaf worker of the first run has finished by now
    assert h.tick() == Status.RUNNING
    h.root.stop(Status.INVALID)


def test_failure_message_is_cleared_when_the_action_runs_again(tmp_path):
    h = Harness(tree_text("SlowWork: {seconds: 0.01, fail: '{fail}'}"), tmp_path)
    h.blackboard["fail"] = True
    assert h.tick_until_done() == Status.FAILURE
    h.blackboard["fail"] = False
    assert h.tick_until_done() == Status.SUCCESS
    assert h.root.feedback_message == ""


def test_work_done_before_the_tick_that_started_it_ends_is_seen_done_the_tick_after(tmp_path):
    """However fast the work, the tick that starts it sees it running: how many ticks a run takes
    does not depend on the threads' speeds (a lockstep run's journal stays the same)."""
    h = Harness(tree_text("SlowWork: {seconds: 0.0, doubled: '{d}'}"), tmp_path)
    start = h.root.initialise

    def start_and_let_it_finish():
        start()
        h.root._run.thread.join(5.0)  # the work is over before this tick's update

    h.root.initialise = start_and_let_it_finish
    assert h.tick() == Status.RUNNING
    assert h.tick() == Status.SUCCESS and h.blackboard["d"] == 0.0
