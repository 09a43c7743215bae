"""BT.CPP 4's built-in nodes beyond the core controls (IfThenElse, WhileDoElse, Switch2…6,
ParallelAll, KeepRunningUntilFailure, Delay, UnsetBlackboard, TestNode), each against BT.CPP's
documented behaviour, halts in the middle of a RUNNING child included; and trees from BT.CPP's
documentation, converted by hand."""

import pytest
from py_trees.common import Status
from support import Harness, load_problems, tree_text
from support import harness as make

from shokunin.runtime import script as scripting


def test_if_then_else_picks_a_branch_and_resumes_it_without_the_condition(tmp_path):
    h = make(
        tmp_path,
        """
        IfThenElse:
          children:
            - ScriptCondition: {name: cond, code: "go"}
            - Scripted: {name: then, script: [RUNNING, SUCCESS]}
            - Scripted: {name: else, script: [FAILURE]}
        """,
        go=True,
    )
    cond, then, otherwise = h["IfThenElse/cond"], h["IfThenElse/then"], h["IfThenElse/else"]
    assert h.tick() == Status.RUNNING and then.ticks == 1
    h.context.blackboard.write("go", False)  # not looked at while the branch runs
    assert h.tick() == Status.SUCCESS and then.ticks == 2 and otherwise.ticks == 0
    assert h.tick() == Status.FAILURE and otherwise.ticks == 1  # a new run reads the condition
    assert cond.status == Status.FAILURE


def test_if_then_else_without_an_else_fails_and_halts_its_running_branch_when_halted(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - ScriptCondition: {code: "allowed"}
            - IfThenElse:
                children:
                  - ScriptCondition: {code: "go"}
                  - Scripted: {name: work, script: [RUNNING]}
        """,
        allowed=True,
        go=False,
    )
    assert h.tick() == Status.FAILURE  # no else branch: FAILURE
    h.context.blackboard.write("go", True)
    assert h.tick() == Status.RUNNING
    h.context.blackboard.write("allowed", False)
    assert h.tick() == Status.FAILURE and h["ReactiveSequence/IfThenElse/work"].halts == 1


def test_while_do_else_ticks_the_condition_every_tick_and_halts_the_other_branch(tmp_path):
    h = make(
        tmp_path,
        """
        WhileDoElse:
          children:
            - ScriptCondition: {name: cond, code: "go"}
            - Scripted: {name: do, script: [RUNNING]}
            - Scripted: {name: else, script: [RUNNING]}
        """,
        go=True,
    )
    do, otherwise = h["WhileDoElse/do"], h["WhileDoElse/else"]
    assert h.tick() == Status.RUNNING and do.ticks == 1
    h.context.blackboard.write("go", False)
    assert h.tick() == Status.RUNNING and do.halts == 1 and otherwise.ticks == 1
    h.context.blackboard.write("go", True)
    assert h.tick() == Status.RUNNING and otherwise.halts == 1 and do.ticks == 2


def test_while_do_else_with_two_children_fails_when_the_condition_does(tmp_path):
    h = make(
        tmp_path,
        """
        WhileDoElse:
          children:
            - ScriptCondition: {code: "go"}
            - Scripted: {name: do, script: [RUNNING]}
        """,
        go=True,
    )
    assert h.tick() == Status.RUNNING
    h.context.blackboard.write("go", False)
    assert h.tick() == Status.FAILURE and h["WhileDoElse/do"].halts == 1


def test_switch_matches_text_numbers_and_enums_and_halts_a_replaced_child(tmp_path):
    scripting.register_enum("LEFT_TEST", 7)
    try:
        h = make(
            tmp_path,
            """
            Switch3:
              variable: "{side}"
              case_1: "up"
              case_2: 2
              case_3: LEFT_TEST
              children:
                - Scripted: {name: up, script: [RUNNING]}
                - Scripted: {name: two, script: [SUCCESS]}
                - Scripted: {name: left, script: [SUCCESS]}
                - Scripted: {name: default, script: [FAILURE]}
            """,
            side="up",
        )
        assert h.tick() == Status.RUNNING
        h.context.blackboard.write("side", "2.0")  # the same number as case 2
        assert h.tick() == Status.SUCCESS and h["Switch3/up"].halts == 1
        h.context.blackboard.write("side", 7)  # the enum's value
        assert h.tick() == Status.SUCCESS and h["Switch3/left"].ticks == 1
        h.context.blackboard.write("side", "down")
        assert h.tick() == Status.FAILURE and h["Switch3/default"].ticks == 1
        h.context.blackboard.remove("side")  # unset: the default
        assert h.tick() == Status.FAILURE and h["Switch3/default"].ticks == 2
    finally:
        del scripting.ENUMS["LEFT_TEST"]


def test_a_switch_needs_one_child_per_case_and_the_default(tmp_path):
    text = tree_text(
        """
        Switch2:
          variable: a
          case_1: a
          case_2: b
          children: [AlwaysSuccess, AlwaysSuccess]
        """
    )
    assert any("at least 3 child" in problem.message for problem in load_problems(tmp_path, text))


@pytest.mark.parametrize(("max_failures", "expected"), [(1, Status.FAILURE), (2, Status.SUCCESS), (-1, Status.SUCCESS)])
def test_parallel_all_waits_for_every_child_then_counts_the_failures(tmp_path, max_failures, expected):
    h = make(
        tmp_path,
        f"""
        ParallelAll:
          max_failures: {max_failures}
          children:
            - Scripted: {{name: fails, script: [FAILURE]}}
            - Scripted: {{name: slow, script: [RUNNING, RUNNING, SUCCESS]}}
            - Scripted: {{name: quick, script: [SUCCESS]}}
        """,
    )
    assert h.tick() == Status.RUNNING and h.tick() == Status.RUNNING
    assert h.tick() == expected
    assert (h["ParallelAll/fails"].ticks, h["ParallelAll/slow"].ticks, h["ParallelAll/quick"].ticks) == (1, 3, 1)


def test_keep_running_until_failure_reruns_a_succeeding_child(tmp_path):
    h = make(
        tmp_path,
        """
        KeepRunningUntilFailure:
          child:
            Sequence:
              children:
                - Script: {code: "n += 1"}
                - ScriptCondition: {code: "n < 3"}
        """,
        n=0,
    )
    assert h.tick() == Status.RUNNING and h.tick() == Status.RUNNING
    assert h.tick() == Status.FAILURE and h.context.blackboard.read("n") == 3


def test_delay_waits_on_the_run_s_clock_before_ticking_its_child_and_again_after_a_halt(tmp_path):
    h = make(
        tmp_path,
        """
        Delay:
          delay_msec: 500
          child:
            Scripted: {name: work, script: [RUNNING, SUCCESS]}
        """,
    )
    work = h["Delay/work"]
    assert h.tick() == Status.RUNNING and work.ticks == 0
    h.now = 0.499
    assert h.tick() == Status.RUNNING and work.ticks == 0
    h.now = 0.5
    assert h.tick() == Status.RUNNING and work.ticks == 1
    assert h.tick() == Status.SUCCESS and work.ticks == 2
    assert h.tick() == Status.RUNNING and work.ticks == 2  # a new run waits again
    h.root.stop(Status.INVALID)
    h.now = 1.2
    assert h.tick() == Status.RUNNING and work.ticks == 2  # halted: waits from the new start


def test_unset_blackboard_removes_an_entry_through_the_subtree_remap(tmp_path):
    text = tree_text(
        """
        Sequence:
          children:
            - Script: {code: "target := 1; other := 2"}
            - SubTree: {id: clear, it: "{target}"}
            - ScriptCondition: {code: "other == 2"}
        """,
        extra="""
        subtrees:
          clear:
            root:
              UnsetBlackboard: {key: it}
        """,
    )
    h = Harness(text, tmp_path)
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"other": 2}


def test_the_test_node_returns_its_status_after_its_delay_and_runs_its_scripts(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - TestNode: {name: ok, async_delay: 100, success_script: "done := true", post_script: "posts += 1"}
            - TestNode: {name: bad, return_status: FAILURE, failure_script: "failed := true", post_script: "posts += 1"}
        """,
        posts=0,
    )
    assert h.tick() == Status.RUNNING and not h.context.blackboard.has("done")
    h.now = 0.1
    assert h.tick() == Status.FAILURE
    assert h.context.blackboard.entries == {"posts": 2, "done": True, "failed": True}


def test_the_test_node_runs_no_script_when_halted(tmp_path):
    h = make(tmp_path, 'TestNode: {async_delay: 1000, post_script: "posts := 1"}')
    assert h.tick() == Status.RUNNING
    h.root.stop(Status.INVALID)
    h.now = 2.0
    assert not h.context.blackboard.has("posts")


def test_bt_cpp_docs_move_base_with_post_conditions(tmp_path):
    """BT.CPP's pre- and post-conditions page: a MoveBase whose outcome is written by
    ``_onSuccess``, ``_onFailure`` and ``_onHalted`` (MoveBase a TestNode here)."""
    for name, value in (("OK", 1), ("ERROR", 2), ("CANCELED", 3)):
        scripting.register_enum(name, value)
    try:
        xml = """<root BTCPP_format="4">
          <BehaviorTree ID="MainTree">
            <ReactiveSequence>
              <ScriptCondition code="!abort"/>
              <TestNode async_delay="2000"
                        _onSuccess="result:=OK" _onFailure="result:=ERROR" _onHalted="result:=CANCELED"/>
            </ReactiveSequence>
          </BehaviorTree>
        </root>"""
        h = Harness(xml, tmp_path, name="tree.xml")
        bb = h.context.blackboard
        bb.write("abort", False)
        assert h.tick() == Status.RUNNING
        bb.write("abort", True)
        assert h.tick() == Status.FAILURE and bb.read("result") == 3  # CANCELED
        bb.write("abort", False)
        assert h.tick() == Status.RUNNING
        h.now = 5.0
        assert h.tick() == Status.SUCCESS and bb.read("result") == 1  # OK
    finally:
        for name in ("OK", "ERROR", "CANCELED"):
            del scripting.ENUMS[name]


def test_bt_cpp_docs_if_then_else_and_switch_trees_load_from_xml_and_run(tmp_path):
    """Shapes from BT.CPP's node reference, in its XML: a Switch on a blackboard string choosing
    a branch, and an IfThenElse whose condition is a script."""
    xml = """<root BTCPP_format="4">
      <BehaviorTree ID="MainTree">
        <Sequence>
          <Script code="mode := 'draw'; strokes := 0"/>
          <Switch2 variable="{mode}" case_1="idle" case_2="draw">
            <AlwaysSuccess/>
            <Repeat num_cycles="3"><Script code="strokes += 1"/></Repeat>
            <AlwaysFailure/>
          </Switch2>
          <IfThenElse>
            <ScriptCondition code="strokes == 3"/>
            <Script code="verdict := 'all drawn'"/>
            <Script code="verdict := 'missing'"/>
          </IfThenElse>
        </Sequence>
      </BehaviorTree>
    </root>"""
    h = Harness(xml, tmp_path, name="tree.xml")
    assert h.tick() == Status.SUCCESS
    assert h.context.blackboard.entries == {"mode": "draw", "strokes": 3, "verdict": "all drawn"}


def test_entry_updates_are_seen_once_by_each_watching_node(tmp_path):
    """WasEntryUpdated, SkipUnlessUpdated and WaitValueUpdate compare the entry's write count
    with the one they saw last (BT.CPP's sequence ids); a script's assignment is a write."""
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - ForceSuccess: {child: {WasEntryUpdated: {name: was, entry: goal}}}
            - SkipUnlessUpdated: {name: skip, entry: "{goal}", child: {Script: {code: "handled += 1"}}}
            - WaitValueUpdate: {name: wait, entry: goal, child: {Script: {code: "waited += 1"}}}
        """,
        handled=0,
        waited=0,
    )
    bb, was = h.context.blackboard, h["ReactiveSequence/ForceSuccess/was"]
    assert h.tick() == Status.RUNNING  # goal never written: not updated; the wait waits
    assert was.status == Status.FAILURE and h["ReactiveSequence/skip"].skipped
    h.context.blackboard.write("goal", 1)
    assert h.tick() == Status.SUCCESS and was.status == Status.SUCCESS
    assert (bb.read("handled"), bb.read("waited")) == (1, 1)
    assert h.tick() == Status.RUNNING and was.status == Status.FAILURE  # not written again
    bb.entries["goal"] = 2  # as a script's assignment writes
    assert h.tick() == Status.SUCCESS and (bb.read("handled"), bb.read("waited")) == (2, 2)
