"""BT.CPP 4's scripting language (docs/tree-authoring.md): its operators and types against
BT.CPP's documented behaviour, its errors, and the Script, ScriptCondition and Precondition
nodes in YAML and BT.CPP XML."""

import builtins
import io
import json
import random

import pytest
from py_trees.common import Status
from support import Harness, load_problems, tree_text
from support import harness as make

from shokunin.runtime import script as scripting
from shokunin.runtime.btcpp_xml import to_xml
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.script import ScriptError, ScriptSyntaxError, compile_script


def run(code: str, **entries):
    return compile_script(code).run(entries), entries


@pytest.mark.parametrize(
    ("code", "value"),
    [
        ("1 + 2 * 3", 7),
        ("(1 + 2) * 3", 9),
        ("7 / 2", 3.5),  # always real, as BT.CPP's doubles
        ("10 - 4 - 3", 3),  # left-associative
        ("-2 * 3", -6),
        ("0x1F & 6", 6),
        ("1 | 4 ^ 1", 4),  # | and ^ bind alike, left to right: (1 | 4) ^ 1
        ("~0", -1),
        ("!0", True),
        ("!'text'", False),
        ("1 < 2 < 3", True),  # chained: 1 < 2 and 2 < 3
        ("3 > 2 > 1", True),
        ("1 < 3 < 2", False),
        ("0.1 + 0.2 == 0.3", True),  # reals equal within float's epsilon
        ("'abc' < 'abd'", True),
        ("'42' == 42", True),  # a string compared with a number is read as one
        ("'hello' + ' ' + 'world'", "hello world"),
        ("'n=' .. 3", "n=3"),
        ("true && !false", True),
        ("1 > 2 || 2 > 1", True),
        ("2 > 1 ? 'yes' : 'no'", "yes"),
        ("'' ? 1 : 2", 2),  # an empty string is false
        ("1.5e2", 150.0),
    ],
)
def test_expressions_have_bt_cpp_s_precedence_and_types(code, value):
    result, _ = run(code)
    assert result == value and type(result) is type(value)


def test_assignments_create_update_and_keep_an_entry_s_type():
    result, entries = run("a := 1; b := 2.5; a += 2; b *= 2; s := 'x'; s = s .. 'y'; a")
    assert result == 3 and entries == {"a": 3, "b": 5.0, "s": "xy"}
    _, entries = run("n = n / 2", n=8)
    assert entries["n"] == 4 and type(entries["n"]) is int  # 4.0 into an int entry stays an int
    for code, entries, message in (
        ("n = n / 3", {"n": 8}, "lose its fraction"),
        ("s := 3", {"s": "text"}, "holds a string"),
        ("missing = 1", {}, "is not set"),
        ("missing += 1", {}, "is not set"),
        ("p := 1", {"p": object()}, "a script assigns numbers"),
    ):
        with pytest.raises(ScriptError, match=message):
            compile_script(code).run(entries)


def test_arithmetic_that_leaves_the_finite_numbers_is_an_error_and_writes_nothing():
    for code in ("x := 1e308 * 10", "x := -1e308 - 1e308", "x := 1e300 / 1e-300"):
        entries = {}
        with pytest.raises(ScriptError, match="is not a finite number"):
            compile_script(code).run(entries)
        assert entries == {}


def test_braces_become_bare_names_for_bt_cpp_and_strings_are_left_as_written():
    script = compile_script("msg := '{kept}' .. {count}; {@top} := {pose.x}")
    assert script.btcpp_text() == "msg := '{kept}' .. count; @top := pose.x"


def test_both_sides_of_and_and_or_are_evaluated_as_in_bt_cpp():
    with pytest.raises(ScriptError, match="'unset' is not set"):
        run("false && unset")
    _, entries = run("x := 0; false && (x := 1) > 0")
    assert entries["x"] == 1


def test_names_enums_fields_and_braces():
    scripting.register_enum("BLUE_TEST", 2)
    try:
        assert run("color := BLUE_TEST; color == 2")[0] is True
        with pytest.raises(ScriptSyntaxError, match="constant"):
            compile_script("BLUE_TEST := 3")
    finally:
        del scripting.ENUMS["BLUE_TEST"]
    assert run("{pose.x} > 0.5 && pose.y == 2", pose={"x": 1.0, "y": 2})[0] is True
    with pytest.raises(ScriptSyntaxError, match="may not start with '_'"):
        compile_script("pose.__class__ == 1")
    with pytest.raises(ScriptSyntaxError, match="field"):
        compile_script("pose.x := 1")
    resolved = compile_script("@top := local", resolve=lambda name: "ROOT:" + name if name[0] == "@" else "sub/" + name)
    assert resolved.reads == {"sub/local"} and resolved.writes == {"ROOT:@top"}


@pytest.mark.parametrize(
    ("code", "column", "message"),
    [
        ("count :=", 9, "expected a value"),
        ("a + * b", 5, "expected a value"),
        ("(a + 1", 7, r"expected '\)'"),
        ("x := 'open", 6, "unterminated string"),
        ("a := b := 1", 8, "expected ';'"),
        ("3 := 4", 3, "must be an entry"),
        ("a ? b", 6, "expected ':'"),
        ("a # b", 3, "unexpected character"),
        ("  ;; ", 1, "empty script"),
        ("x := 2 * 1e999", 10, "1e999 is not a finite number"),
    ],
)
def test_a_script_that_does_not_parse_names_the_column(code, column, message):
    with pytest.raises(ScriptSyntaxError, match=message) as caught:
        compile_script(code)
    assert caught.value.column == column


def test_random_scripts_never_run_python_and_never_crash_the_parser_or_the_loader(tmp_path):
    """A fuzz test: random token soups and random text either compile or raise
    ScriptSyntaxError; compiled ones run or raise ScriptError; eval, exec and compile are never
    called (they are replaced, while the scripts are made and run, by one that counts); in a
    tree file they load or are a LoadError with a place."""
    rng = random.Random(7)
    pieces = ["a", "b", "@c", "{d}", "e.f", "1", "2.5", "0x3", "'s'", "true", "__import__", "os.system"]
    pieces += [":=", "=", "+=", "/=", "+", "-", "*", "/", "..", "&&", "||", "!", "~", "&", "|", "^"]
    pieces += ["==", "<", ">=", "?", ":", "(", ")", ";", "'", "{", "}", "\\", "\n", "é", "#"]
    codes = []
    for _ in range(3000):
        if rng.random() < 0.8:
            codes.append(" ".join(rng.choice(pieces) for _ in range(rng.randint(1, 12))))
        else:
            codes.append("".join(chr(rng.randint(0, 0x2FF)) for _ in range(rng.randint(0, 30))))
    python_calls, compiled, columns_ok, entries_ok = [], 0, True, True
    originals = {name: getattr(builtins, name) for name in ("eval", "exec", "compile")}
    for name in originals:
        setattr(builtins, name, lambda *args, _name=name, **kwargs: python_calls.append(_name))
    try:
        for code in codes:
            try:
                script = compile_script(code)
            except ScriptSyntaxError as exc:
                columns_ok &= 1 <= exc.column <= len(code) + 1
                continue
            compiled += 1
            entries = {"a": 1, "b": 2.0, "c": "x", "d": True, "e": {"f": 3}}
            try:
                script.run(entries)
            except ScriptError:
                pass
            entries_ok &= all(isinstance(v, (bool, int, float, str, dict)) for v in entries.values())
    finally:
        for name, original in originals.items():
            setattr(builtins, name, original)
    assert python_calls == [] and columns_ok and entries_ok
    assert compiled > 50  # the soup does make scripts that run
    loaded = 0
    for index, code in enumerate(codes[:300]):  # through the loader, as a Script port and a condition
        path = tmp_path / f"fuzz{index}.yaml"
        path.write_text(
            tree_text(
                f"Sequence: {{children: [{{Script: {{code: {json.dumps(code)}, _skipIf: {json.dumps(code)}}}}}]}}"
            )
        )
        try:
            load_tree(path)
            loaded += 1
        except LoadError as exc:
            assert all(problem.location.line >= 1 for problem in exc.problems), exc
    assert 0 < loaded < 300
    with pytest.raises(ScriptSyntaxError, match="nested deeper"):
        compile_script("(" * 500 + "1" + ")" * 500)


def test_script_and_script_condition_read_and_write_the_tree_s_blackboard(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Script: {code: "count := 0; limit := 3"}
            - Repeat:
                num_cycles: 5
                child:
                  Script: {code: "count += 1"}
            - ScriptCondition: {name: enough, code: "{count} >= limit && count == 5"}
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert h.context.blackboard.entries == {"count": 5, "limit": 3}
    h = make(tmp_path, 'ScriptCondition: {code: "{count} >= limit"}')
    h.context.blackboard.write("count", 2)
    h.context.blackboard.write("limit", 3)
    assert h.tick() == Status.FAILURE
    assert h.root.feedback_message == "'{count} >= limit' does not hold (count = 2, limit = 3)"


def test_a_script_in_a_subtree_writes_its_own_entries_and_the_ones_remapped(tmp_path):
    text = tree_text(
        """
        Sequence:
          children:
            - Script: {code: "total := 10"}
            - SubTree: {id: add, sum: "{total}"}
        """,
        extra="""
        subtrees:
          add:
            root:
              Script: {code: "step := 5; sum += step; @seen := true"}
        """,
    )
    h = Harness(text, tmp_path)
    assert h.tick() == Status.SUCCESS
    entries = h.context.blackboard.entries
    assert entries["total"] == 15 and entries["seen"] is True
    assert "step" not in entries and any(key.endswith("/step") for key in entries)


def test_a_script_error_at_run_time_names_the_node_and_the_script(tmp_path):
    h = make(tmp_path, 'Script: {code: "n = n + 1"}')
    with pytest.raises(ScriptError, match=r"Script: code 'n = n \+ 1': entry 'n' is not set"):
        h.tick()


def test_a_script_that_does_not_parse_is_a_load_error_with_its_place(tmp_path):
    text = tree_text(
        """
        Sequence:
          children:
            - Script: {code: "ok := 1"}
            - ScriptCondition: {code: "ok == (1 +"}
        """
    )
    (problem,) = load_problems(tmp_path, text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "ok == (1 +" in row)
    column = text.splitlines()[line - 1].index('"ok == (1 +') + 1
    assert (problem.location.line, problem.location.col) == (line, column)
    assert "column 11: expected a value" in problem.message and "'ok == (1 +'" in problem.message


def test_precondition_ticks_its_child_only_when_the_script_holds_as_it_starts(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Script: {code: "go := false"}
            - Precondition:
                if: "go"
                else: RUNNING
                child:
                  Scripted: {name: work, script: [RUNNING, RUNNING, SUCCESS]}
        """,
    )
    work = h["Sequence/Precondition/work"]
    assert h.tick() == Status.RUNNING and work.ticks == 0  # else: RUNNING, the child not ticked
    h.context.blackboard.write("go", True)
    assert h.tick() == Status.RUNNING and work.ticks == 1
    h.context.blackboard.write("go", False)  # no longer checked while the child runs
    assert h.tick() == Status.RUNNING and work.ticks == 2
    assert h.tick() == Status.SUCCESS and work.ticks == 3


def test_a_halted_precondition_checks_its_script_again_when_next_started(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - ScriptCondition: {name: allowed, code: "{allowed}"}
            - Precondition:
                if: "ready"
                child:
                  Scripted: {name: work, script: [RUNNING]}
        """,
    )
    h.context.blackboard.write("allowed", True)
    h.context.blackboard.write("ready", True)
    work = h["ReactiveSequence/Precondition/work"]
    assert h.tick() == Status.RUNNING and work.ticks == 1
    h.context.blackboard.write("allowed", False)
    assert h.tick() == Status.FAILURE and work.halts == 1
    h.context.blackboard.write("allowed", True)
    h.context.blackboard.write("ready", False)
    assert h.tick() == Status.FAILURE and work.ticks == 1  # checked again: else FAILURE


def test_scripts_load_from_bt_cpp_xml_and_are_written_back_as_bt_cpp_reads_them(tmp_path):
    xml = """<root BTCPP_format="4" main_tree_to_execute="t">
      <BehaviorTree ID="t">
        <Sequence>
          <Script code=" msg:='hello world'; A:=42; B:=3.14 " />
          <Precondition if="A&gt;-B &amp;&amp; msg != 'bye'" else="FAILURE">
            <ScriptCondition code="{A} == 42" />
          </Precondition>
        </Sequence>
      </BehaviorTree>
    </root>"""
    h = Harness(xml, tmp_path, name="tree.xml")
    assert h.tick() == Status.SUCCESS
    assert h.context.blackboard.entries == {"msg": "hello world", "A": 42, "B": 3.14}
    written = to_xml(h.spec)
    assert 'code="A == 42"' in written  # braces are shokunin's; BT.CPP reads bare names
    assert "&amp;&amp;" in written and "<TreeNodesModel" not in written.split("Precondition")[0]
    (tmp_path / "again").mkdir()
    again = Harness(written, tmp_path / "again", name="back.xml")
    assert again.tick() == Status.SUCCESS
    assert again.context.blackboard.entries == h.context.blackboard.entries


def test_failure_if_and_success_if_decide_a_starting_node_without_ticking_it(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: gated, script: [SUCCESS], _failureIf: "blocked", _successIf: "done"}
            - Scripted: {name: long, script: [RUNNING, RUNNING, SUCCESS], _failureIf: "stop"}
        """,
    )
    bb = h.context.blackboard
    gated, long = h["Sequence/gated"], h["Sequence/long"]
    for key, value in {"blocked": True, "done": True, "stop": False}.items():
        bb.write(key, value)
    assert h.tick() == Status.FAILURE and gated.ticks == 0  # _failureIf is checked first
    bb.write("blocked", False)
    assert h.tick() == Status.RUNNING and gated.ticks == 0 and long.ticks == 1  # _successIf
    bb.write("stop", True)  # not checked again while the node runs
    assert h.tick() == Status.RUNNING and long.ticks == 2
    assert h.tick() == Status.SUCCESS and long.ticks == 3
    assert h.tick() == Status.FAILURE and long.ticks == 3  # checked as it starts again


def test_post_conditions_run_as_a_node_finishes_before_its_parent_goes_on(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Script: {code: "wins := 0; losses := 0; ends := 0"}
            - Fallback:
                children:
                  - Scripted: {name: try, script: [RUNNING, FAILURE], _onFailure: "losses += 1", _post: "ends += 1"}
                  - Scripted: {name: other, script: [SUCCESS], _onSuccess: "wins += 1", _post: "ends += 1"}
            - ScriptCondition: {code: "wins == 1 && losses == 1 && ends == 2"}
            - Scripted: {name: refused, script: [SUCCESS], _failureIf: "true", _onFailure: "losses += 10"}
        """,
    )
    assert h.tick() == Status.RUNNING
    assert h.context.blackboard.entries["ends"] == 0  # RUNNING is not finished
    assert h.tick() == Status.FAILURE  # the last child refused by its _failureIf ...
    assert h.context.blackboard.entries == {"wins": 1, "losses": 11, "ends": 2}  # ... ran its _onFailure


def test_on_halted_runs_when_a_running_node_is_halted_only(tmp_path):
    h = make(
        tmp_path,
        """
        ReactiveSequence:
          children:
            - ScriptCondition: {code: "{go}"}
            - Scripted: {name: work, script: [RUNNING, SUCCESS], _onHalted: "halts := halts + 1", _post: "posts := 1"}
        """,
    )
    bb = h.context.blackboard
    bb.write("go", True)
    bb.write("halts", 0)
    assert h.tick() == Status.RUNNING
    bb.write("go", False)
    assert h.tick() == Status.FAILURE and bb.read("halts") == 1 and not bb.has("posts")
    bb.write("go", True)
    assert h.tick() == Status.RUNNING and h.tick() == Status.SUCCESS
    assert bb.read("halts") == 1 and bb.read("posts") == 1


def test_conditions_on_a_subtree_read_the_parent_s_entries(tmp_path):
    text = tree_text(
        """
        Sequence:
          children:
            - Script: {code: "skip := true; after := 0"}
            - SubTree: {id: inner, _successIf: "skip", _post: "after := 1"}
        """,
        extra="""
        subtrees:
          inner:
            root:
              AlwaysFailure
        """,
    )
    h = Harness(text, tmp_path)
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"skip": True, "after": 1}


def test_a_condition_that_does_not_parse_is_a_load_error(tmp_path):
    text = tree_text(
        """
        Sequence:
          children:
            - AlwaysSuccess: {_skipIf: "a +"}
            - AlwaysSuccess: {_onSuccess: "a :="}
        """
    )
    messages = [problem.message for problem in load_problems(tmp_path, text)]
    assert any("'_skipIf': column 4: expected a value" in m for m in messages)
    assert any("'_onSuccess': column 5: expected a value" in m for m in messages)


def test_skip_if_skips_a_node_its_sequence_and_fallback_pass_over_and_the_journal_shows(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: a, script: [FAILURE], _skipIf: "true"}
            - Fallback:
                children:
                  - Scripted: {name: b, script: [SUCCESS], _skipIf: "skip_b"}
                  - Scripted: {name: c, script: [SUCCESS]}
        """,
    )
    h.context.blackboard.write("skip_b", True)
    assert h.tick() == Status.SUCCESS  # a skipped, not failed; b skipped, c succeeded
    assert (h["Sequence/a"].ticks, h["Sequence/Fallback/b"].ticks, h["Sequence/Fallback/c"].ticks) == (0, 0, 1)
    assert ("Sequence/a", "SKIPPED") in h.events and ("Sequence/Fallback/b", "SKIPPED") in h.events
    assert h["Sequence/a"].status == Status.INVALID  # as if never started


@pytest.mark.parametrize("control", ["Sequence", "ReactiveSequence", "Fallback", "ReactiveFallback", "Parallel"])
def test_a_control_whose_children_are_all_skipped_is_skipped(tmp_path, control):
    h = make(
        tmp_path,
        f"""
        Sequence:
          children:
            - {control}:
                children:
                  - AlwaysFailure: {{_skipIf: "true"}}
                  - AlwaysFailure: {{_skipIf: "true"}}
            - Script: {{code: "after := 1"}}
        """,
    )
    assert h.tick() == Status.SUCCESS and h.context.blackboard.read("after") == 1
    assert h[f"Sequence/{control}"].skipped and (f"Sequence/{control}", "SKIPPED") in h.events


def test_while_skips_a_node_that_has_not_started_and_halts_one_that_runs(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Scripted: {name: work, script: [RUNNING], _while: "go", _onHalted: "halted := true"}
            - Script: {code: "after := 1"}
        """,
    )
    bb, work = h.context.blackboard, h["Sequence/work"]
    bb.write("go", False)
    assert h.tick() == Status.SUCCESS and work.ticks == 0  # skipped before it started
    bb.write("go", True)
    assert h.tick() == Status.RUNNING and work.ticks == 1
    assert h.tick() == Status.RUNNING and work.ticks == 2  # _while checked on every tick
    bb.write("go", False)
    assert h.tick() == Status.SUCCESS and work.halts == 1 and bb.read("halted") is True


def test_decorators_pass_skipped_on_and_parallel_all_does_not_count_it(tmp_path):
    h = make(
        tmp_path,
        """
        Sequence:
          children:
            - Inverter: {name: inv, child: {AlwaysSuccess: {_skipIf: "true"}}}
            - Retry: {name: retry, num_attempts: 3, child: {AlwaysFailure: {_skipIf: "true"}}}
            - Precondition: {name: pre, if: "false", else: SKIPPED, child: AlwaysFailure}
            - ParallelAll:
                children:
                  - AlwaysFailure: {_skipIf: "true"}
                  - AlwaysSuccess
        """,
    )
    assert h.tick() == Status.SUCCESS
    assert all(h[f"Sequence/{name}"].skipped for name in ("inv", "retry", "pre"))
    assert h["Sequence/ParallelAll"].status == Status.SUCCESS


def test_a_skipped_root_ends_the_run_skipped_and_not_failed(tmp_path):
    from shokunin.runtime.loader import load_tree
    from shokunin.runtime.runner import run_tree

    (tmp_path / "tree.yaml").write_text(tree_text('AlwaysFailure: {_skipIf: "true"}'))
    result = run_tree(load_tree(tmp_path / "tree.yaml"), stream=io.StringIO())
    assert (result.status, result.exit_code) == ("SKIPPED", 0)


def test_the_journal_writes_skipped_and_show_prints_the_conditions(tmp_path):
    import json

    from shokunin.runtime.loader import load_tree
    from shokunin.runtime.runner import run_tree
    from shokunin.runtime.show import ascii_tree

    root = """
        Sequence:
          children:
            - Script: {code: "n := 2"}
            - AlwaysFailure: {name: gated, _skipIf: "n > 1", _onFailure: "n := 0"}
        """
    (tmp_path / "tree.yaml").write_text(tree_text(root))
    tree = load_tree(tmp_path / "tree.yaml")
    assert 'gated"  _skipIf=n > 1  _onFailure=n := 0' in ascii_tree(tree)
    result = run_tree(tree, journal_path=str(tmp_path / "run.jsonl"), stream=io.StringIO())
    events = [json.loads(line) for line in (tmp_path / "run.jsonl").read_text().splitlines()]
    assert result.status == "SUCCESS"
    assert {"node": "Sequence/gated", "status": "SKIPPED"}.items() <= next(
        e for e in events if e.get("node") == "Sequence/gated"
    ).items()


def test_bt_cpp_docs_open_the_door_only_if_it_is_closed(tmp_path):
    """BT.CPP's pre- and post-conditions page: ``<OpenDoor _skipIf="!door_closed"/>`` replaces
    a Fallback of an inverted IsDoorClosed and OpenDoor (the actions are TestNodes here)."""
    xml = """<root BTCPP_format="4">
      <BehaviorTree ID="MainTree">
        <Sequence>
          <TestNode name="OpenDoor" _skipIf="!door_closed" success_script="opened := true"/>
          <TestNode name="PassThroughDoor" success_script="passed := true"/>
        </Sequence>
      </BehaviorTree>
    </root>"""
    for closed in (True, False):
        h = Harness(xml, tmp_path, name=f"door_{closed}.xml")
        h.context.blackboard.write("door_closed", closed)
        assert h.tick() == Status.SUCCESS
        assert h.context.blackboard.has("opened") is closed and h.context.blackboard.read("passed") is True


def test_conditions_are_read_from_and_written_to_bt_cpp_xml(tmp_path):
    xml = """<root BTCPP_format="4" main_tree_to_execute="t">
      <BehaviorTree ID="t">
        <Sequence>
          <Script code="n := 0" />
          <AlwaysFailure _successIf="{n} == 0" _onSuccess="n += 1" />
        </Sequence>
      </BehaviorTree>
    </root>"""
    h = Harness(xml, tmp_path, name="tree.xml")
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"n": 1}
    written = to_xml(h.spec)
    assert '_successIf="n == 0"' in written and '_onSuccess="n += 1"' in written
