"""Control nodes follow BehaviorTree.CPP v4: memory, reactivity and halting."""

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.errors import LoadError


def make(tmp_path, root, **kw):
    return Harness(tree_text(root), tmp_path, **kw)


def test_sequence_succeeds_when_all_children_succeed_in_one_tick(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [SUCCESS]}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert (h["Sequence/a"].ticks, h["Sequence/b"].ticks) == (1, 1)


def test_sequence_resumes_the_running_child_without_reticking_earlier_ones(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [RUNNING, RUNNING, SUCCESS]}
        """,
    )
    assert h.tick() == Status.RUNNING
    assert h.tick() == Status.RUNNING
    assert h.tick() == Status.SUCCESS
    assert h["Sequence/a"].ticks == 1
    assert h["Sequence/b"].ticks == 3


def test_sequence_fails_and_starts_over_from_the_first_child(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [FAILURE]}
            - Scripted: {name: c, script: [SUCCESS]}
        """,
    )
    assert h.tick() == Status.FAILURE
    assert h.tick() == Status.FAILURE
    assert h["Sequence/a"].ticks == 2
    assert h["Sequence/c"].ticks == 0


def test_sequence_with_memory_resumes_at_the_failed_child(tmp_path):
    h = make(
        tmp_path,
        """
        SequenceWithMemory:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [FAILURE]}
        """,
    )
    assert h.tick() == Status.FAILURE
    assert h.tick() == Status.FAILURE
    assert h["SequenceWithMemory/a"].ticks == 1
    assert h["SequenceWithMemory/b"].ticks == 2


def test_sequence_with_memory_starts_over_after_success(tmp_path):
    h = make(
        tmp_path,
        """
        SequenceWithMemory:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [RUNNING, SUCCESS]}
        """,
    )
    assert [h.tick(), h.tick(), h.tick()] == [Status.RUNNING, Status.SUCCESS, Status.RUNNING]
    assert h["SequenceWithMemory/a"].ticks == 2


def test_reactive_sequence_reticks_earlier_children_every_tick(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - Scripted: {name: check, script: [SUCCESS]}
            - Scripted: {name: act, script: [RUNNING]}
        """,
    )
    h.tick(3)
    assert h["ReactiveSequence/check"].ticks == 3


def test_reactive_sequence_halts_the_running_action_in_the_tick_its_condition_fails(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - Compare: {key: go, op: "==", value: true}
            - Scripted: {name: act, script: [RUNNING]}
        """,
    )
    h.blackboard["go"] = True
    assert h.tick(2) == Status.RUNNING
    act = h["ReactiveSequence/act"]
    assert act.status == Status.RUNNING
    h.blackboard["go"] = False
    assert h.tick() == Status.FAILURE
    assert act.status == Status.INVALID
    assert act.halts == 1
    assert act.ticks == 2  # not ticked again in the tick that halted it


def test_fallback_tries_children_in_order_until_one_succeeds(tmp_path):
    h = make(
        tmp_path,
        """
        Fallback:
          children:
            - Scripted: {name: a, script: [FAILURE]}
            - Scripted: {name: b, script: [SUCCESS]}
            - Scripted: {name: c, script: [SUCCESS]}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert [h[f"Fallback/{n}"].ticks for n in "abc"] == [1, 1, 0]


def test_fallback_remembers_the_running_child_and_fails_when_all_fail(tmp_path):
    h = make(
        tmp_path,
        """
        Fallback:
          children:
            - Scripted: {name: a, script: [FAILURE]}
            - Scripted: {name: b, script: [RUNNING, FAILURE]}
        """,
    )
    assert h.tick() == Status.RUNNING
    assert h.tick() == Status.FAILURE
    assert h["Fallback/a"].ticks == 1


def test_reactive_fallback_halts_a_running_later_child_when_an_earlier_one_succeeds(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveFallback:
          children:
            - Compare: {key: done, op: "==", value: true}
            - Scripted: {name: work, script: [RUNNING]}
        """,
    )
    assert h.tick(2) == Status.RUNNING
    work = h["ReactiveFallback/work"]
    h.blackboard["done"] = True
    assert h.tick() == Status.SUCCESS
    assert work.halts == 1 and work.status == Status.INVALID


def test_parallel_default_needs_all_successes_and_does_not_retick_finished_children(tmp_path):
    h = make(
        tmp_path,
        """
        Parallel:
          children:
            - Scripted: {name: a, script: [SUCCESS]}
            - Scripted: {name: b, script: [RUNNING, RUNNING, SUCCESS]}
        """,
    )
    assert [h.tick(), h.tick(), h.tick()] == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert h["Parallel/a"].ticks == 1


def test_parallel_success_threshold_halts_the_others(tmp_path):
    h = make(
        tmp_path,
        """
        Parallel:
          success_count: 1
          children:
            - Scripted: {name: slow, script: [RUNNING]}
            - Scripted: {name: fast, script: [RUNNING, SUCCESS]}
        """,
    )
    assert h.tick() == Status.RUNNING
    assert h.tick() == Status.SUCCESS
    assert h["Parallel/slow"].halts == 1


def test_parallel_failure_threshold(tmp_path):
    h = make(
        tmp_path,
        """
        Parallel:
          success_count: 1
          failure_count: 2
          children:
            - Scripted: {name: a, script: [FAILURE]}
            - Scripted: {name: b, script: [RUNNING, FAILURE]}
            - Scripted: {name: c, script: [RUNNING]}
        """,
    )
    assert h.tick() == Status.RUNNING  # one failure of two allowed
    assert h.tick() == Status.FAILURE
    assert h["Parallel/c"].halts == 1


def test_parallel_fails_once_success_is_impossible(tmp_path):
    h = make(
        tmp_path,
        """
        Parallel:
          success_count: 2
          failure_count: -1
          children:
            - Scripted: {name: a, script: [FAILURE]}
            - Scripted: {name: b, script: [RUNNING]}
        """,
    )
    assert h.tick() == Status.FAILURE


def test_parallel_threshold_larger_than_children_is_a_load_error(tmp_path):
    with pytest.raises(LoadError, match="success_count 3 is impossible with 2 children"):
        make(
            tmp_path,
            """
            Parallel:
              success_count: 3
              children: [AlwaysSuccess, AlwaysSuccess]
            """,
        )


def test_halting_the_root_halts_every_running_descendant(tmp_path):
    h = make(
        tmp_path,
        """
        Parallel:
          children:
            - Sequence:
                children:
                  - Scripted: {name: deep, script: [RUNNING]}
            - Scripted: {name: side, script: [RUNNING]}
        """,
    )
    h.tick()
    h.root.stop(Status.INVALID)
    assert h["Parallel/Sequence/deep"].halts == 1
    assert h["Parallel/side"].halts == 1
    assert all(node.status == Status.INVALID for node in h.nodes.values())


@pytest.mark.parametrize("value,expected", [("2.5", Status.SUCCESS), (2.5, Status.SUCCESS), ("1.5", Status.FAILURE)])
def test_compare_reads_text_numbers_as_numbers(tmp_path, value, expected):
    h = make(tmp_path, f"Compare: {{key: n, op: '<', value: {value!r}}}")
    h.blackboard["n"] = 2
    assert h.tick() == expected


def test_the_context_keeps_the_latest_node_that_failed_and_why(tmp_path):
    h = Harness(
        tree_text("""
        Fallback:
          children:
            - Compare: {key: missing, op: "==", value: 1}
            - AlwaysSuccess
        """),
        tmp_path,
    )
    assert h.tick() == Status.SUCCESS
    assert h.context.last_failure == ("Fallback/Compare", "entry 'missing' is not set")
