"""Decorators follow BehaviorTree.CPP v4: counting, same-tick re-runs, timeouts, subtrees."""

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.errors import LoadError


def make(tmp_path, root, extra=""):
    return Harness(tree_text(root, extra), tmp_path)


COUNT_TO_THREE = """
    Sequence:
      children:
        - Increment: {key: tries}
        - Compare: {key: tries, op: ">=", value: 3}
"""


def test_retry_reruns_a_failed_child_within_the_same_tick(tmp_path):
    h = make(tmp_path, "Retry:\n  num_attempts: 5\n  child:" + COUNT_TO_THREE.replace("\n", "\n    "))
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["tries"] == 3


def test_retry_fails_when_its_attempts_are_used_up(tmp_path):
    h = make(
        tmp_path,
        """
        Retry:
          num_attempts: 3
          child: {Scripted: {script: [FAILURE]}}
        """,
    )
    assert h.tick() == Status.FAILURE
    assert h["Retry/Scripted"].ticks == 3
    assert h.events.count(("Retry/Scripted", "FAILURE")) == 3  # one journal event per attempt


def test_retry_passes_running_through_and_keeps_counting(tmp_path):
    h = make(
        tmp_path,
        """
        Retry:
          num_attempts: 2
          child: {Scripted: {script: [RUNNING, FAILURE]}}
        """,
    )
    assert [h.tick(), h.tick(), h.tick()] == [Status.RUNNING, Status.RUNNING, Status.FAILURE]


def test_retry_forever_makes_one_attempt_per_tick(tmp_path):
    h = make(
        tmp_path,
        """
        Retry:
          num_attempts: -1
          child: {Scripted: {script: [FAILURE]}}
        """,
    )
    assert h.tick(5) == Status.RUNNING
    assert h["Retry/Scripted"].ticks == 5


def test_repeat_runs_a_successful_child_num_cycles_times_and_stops_on_failure(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Repeat:
                num_cycles: 4
                child: {Increment: {key: n}}
            - Repeat:
                num_cycles: 3
                child: {AlwaysFailure: {}}
        """,
    )
    assert h.tick() == Status.FAILURE
    assert h.blackboard["n"] == 4
    assert h.events.count(("Sequence/Repeat#2/AlwaysFailure", "FAILURE")) == 1


@pytest.mark.parametrize("decorator,port", [("Retry", "num_attempts"), ("Repeat", "num_cycles")])
def test_counts_below_minus_one_are_load_errors(tmp_path, decorator, port):
    with pytest.raises(LoadError, match=f"{port} must be 0 or more, or -1 for forever"):
        make(tmp_path, f"{decorator}: {{{port}: -2, child: AlwaysSuccess}}")


@pytest.mark.parametrize(
    "decorator,port,expected", [("Retry", "num_attempts", "FAILURE"), ("Repeat", "num_cycles", "SUCCESS")]
)
def test_zero_runs_finish_at_once_without_ticking_the_child(tmp_path, decorator, port, expected):
    h = make(tmp_path, f"{decorator}: {{{port}: 0, child: {{Scripted: {{script: [SUCCESS]}}}}}}")
    assert h.tick() == Status[expected]
    assert h[f"{decorator}/Scripted"].ticks == 0


def test_timeout_halts_its_child_and_fails(tmp_path):
    h = make(
        tmp_path,
        """
        Timeout:
          seconds: 2
          child: {Scripted: {script: [RUNNING]}}
        """,
    )
    assert h.tick() == Status.RUNNING
    h.now = 1.0
    assert h.tick() == Status.RUNNING
    h.now = 2.5
    assert h.tick() == Status.FAILURE
    child = h["Timeout/Scripted"]
    assert child.halts == 1 and child.status == Status.INVALID
    assert h["Timeout"].feedback_message == "timed out after 2 s"


def test_timeout_returns_the_child_result_when_it_finishes_in_time(tmp_path):
    h = make(tmp_path, "Timeout: {seconds: 1, child: {Scripted: {script: [RUNNING, FAILURE]}}}")
    assert [h.tick(), h.tick()] == [Status.RUNNING, Status.FAILURE]


def test_timeout_message_belongs_to_the_run_that_timed_out(tmp_path):
    h = make(tmp_path, "Timeout: {seconds: 1, child: {Scripted: {script: [RUNNING, FAILURE]}}}")
    h.tick()
    h.now = 5.0
    assert h.tick() == Status.FAILURE and h["Timeout"].feedback_message
    assert [h.tick(), h.tick()] == [Status.RUNNING, Status.FAILURE]
    assert h["Timeout"].feedback_message == ""


def test_timeout_restarts_its_clock_on_each_run(tmp_path):
    h = make(tmp_path, "Timeout: {seconds: 1, child: {Scripted: {script: [RUNNING, SUCCESS]}}}")
    h.tick(2)
    h.now = 10.0
    assert h.tick() == Status.RUNNING  # a new run, a new deadline


@pytest.mark.parametrize(
    "decorator,child,expected",
    [
        ("Inverter", "SUCCESS", "FAILURE"),
        ("Inverter", "FAILURE", "SUCCESS"),
        ("Inverter", "RUNNING", "RUNNING"),
        ("ForceSuccess", "FAILURE", "SUCCESS"),
        ("ForceSuccess", "SUCCESS", "SUCCESS"),
        ("ForceSuccess", "RUNNING", "RUNNING"),
        ("ForceFailure", "SUCCESS", "FAILURE"),
        ("ForceFailure", "FAILURE", "FAILURE"),
        ("ForceFailure", "RUNNING", "RUNNING"),
    ],
)
def test_result_rewriting_decorators(tmp_path, decorator, child, expected):
    h = make(tmp_path, f"{decorator}: {{child: {{Scripted: {{script: [{child}]}}}}}}")
    assert h.tick() == Status[expected]


def test_run_once_then_skip_is_skipped_after_its_run(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - RunOnce: {child: {Scripted: {name: once, script: [RUNNING, FAILURE]}}}
            - Scripted: {name: after, script: [SUCCESS]}
        """,
    )
    assert [h.tick(), h.tick(), h.tick(), h.tick()] == [Status.RUNNING, Status.FAILURE, Status.SUCCESS, Status.SUCCESS]
    assert h["Sequence/RunOnce/once"].ticks == 2 and h["Sequence/after"].ticks == 2
    assert h["Sequence/RunOnce"].skipped and ("Sequence/RunOnce", "SKIPPED") in h.events


def test_run_once_repeats_the_result_without_then_skip(tmp_path):
    h = make(tmp_path, "RunOnce: {then_skip: false, child: {Scripted: {script: [FAILURE]}}}")
    assert [h.tick(), h.tick()] == [Status.FAILURE, Status.FAILURE]
    assert h["RunOnce/Scripted"].ticks == 1


def test_decorator_needs_exactly_one_child(tmp_path):
    with pytest.raises(LoadError, match="Inverter takes exactly one child"):
        make(tmp_path, "Inverter: {}")


SUBTREES = """
subtrees:
  bump:
    root:
      Sequence:
        children:
          - Increment: {key: private}
          - Increment: {key: target}
"""


def test_subtree_remaps_entries_to_the_parent_and_keeps_the_rest_private(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - SubTree: {id: bump, name: first, target: "{count}"}
            - SubTree: {id: bump, name: second, target: "{count}"}
        """,
        SUBTREES,
    )
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["count"] == 2
    assert h.blackboard["Sequence/first/private"] == 1
    assert h.blackboard["Sequence/second/private"] == 1
    assert "private" not in h.blackboard and "target" not in h.blackboard


def test_subtree_literal_remap_seeds_the_subtree_entry(tmp_path):
    h = make(tmp_path, "SubTree: {id: bump, target: 41}", SUBTREES)
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["bump/target"] == 42


def test_subtree_autoremap_and_root_entries(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - SetBlackboard: {output_key: target, value: 10}
            - SubTree: {id: bump, _autoremap: true}
            - SubTree: {id: reader, name: r}
        """,
        SUBTREES
        + """
  reader:
    root:
      SetBlackboard: {output_key: copy, value: "{@target}"}
""",
    )
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["target"] == 11
    assert h.blackboard["private"] == 1  # autoremap shares every entry with the parent
    assert h.blackboard["Sequence/r/copy"] == 11


def test_subtree_remap_of_an_entry_it_does_not_use_is_an_error(tmp_path):
    with pytest.raises(LoadError, match="subtree 'bump' has no entry 'targt' \\(expected target\\)"):
        make(tmp_path, "SubTree: {id: bump, targt: '{x}'}", SUBTREES)


def test_literal_remaps_are_set_once_when_the_tree_is_built(tmp_path):
    h = make(
        tmp_path,
        """
        Repeat:
          num_cycles: 3
          child: {SubTree: {id: counter, c: 10}}
        """,
        """
        subtrees:
          counter: {root: {Increment: {key: c}}}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["Repeat/counter/c"] == 13  # as BT.CPP: not reset to 10 on every start


def test_autoremap_keeps_literal_remaps_and_underscore_entries_in_the_subtree(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - SetBlackboard: {output_key: x, value: 1}
            - SubTree: {id: s, _autoremap: true, x: 5}
            - SubTree: {id: s, name: again, _autoremap: true}
        """,
        """
        subtrees:
          s:
            root:
              Sequence:
                children:
                  - Increment: {key: x}
                  - Increment: {key: _scratch}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["Sequence/s/x"] == 6  # the seeded entry is the subtree's own
    assert h.blackboard["x"] == 2  # the second instance shares x with the parent
    assert h.blackboard["Sequence/s/_scratch"] == 1 and "_scratch" not in h.blackboard


def test_loop_runs_its_child_for_each_item_and_resumes_at_the_item_that_failed(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - SetBlackboard: {output_key: items, value: [a, b, c]}
            - Loop:
                items: "{items}"
                value: "{item}"
                index: "{at}"
                child:
                  Sequence:
                    children:
                      - Increment: {key: runs}
                      - Compare: {key: item, op: "!=", value: "{stop}"}
        """,
    )
    h.context.blackboard.write("stop", "b")
    assert h.tick() == Status.FAILURE  # failed at b
    assert (h.blackboard["item"], h.blackboard["at"], h.blackboard["runs"]) == ("b", 1, 2)
    h.context.blackboard.write("stop", "none")
    assert h.tick() == Status.SUCCESS  # resumed at b, not at a
    assert h.blackboard["runs"] == 4 and h.blackboard["item"] == "c"
    assert h.tick() == Status.SUCCESS and h.blackboard["runs"] == 7  # done: a new run starts over


def test_loop_over_no_items_succeeds_without_running_its_child(tmp_path):
    h = make(
        tmp_path,
        """
        Loop:
          items: []
          value: "{item}"
          child: {Scripted: {script: [FAILURE]}}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert h["Loop/Scripted"].ticks == 0
