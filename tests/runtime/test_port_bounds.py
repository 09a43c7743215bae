"""Every literal and parameter is checked when the tree loads: a count, a duration, a force or a
speed that would loop, wait or press for ever, or that a driver would refuse mid-task, is a load
error naming the port and the node's file:line, whether written in the tree or given by ``--set``."""

import math
import re

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.ports import convert, convert_text

TREE = tree_text(
    """
    Sequence:
      children:
        - Repeat: {num_cycles: "${n}", child: AlwaysSuccess}
        - Retry: {num_attempts: "${attempts}", child: AlwaysSuccess}
        - Wait: {seconds: "${s}"}
        - Timeout: {seconds: "${limit}", child: AlwaysSuccess}
        - Delay: {delay_msec: "${ms}", child: AlwaysSuccess}
        - Increment: {key: x, by: "${by}"}
        - SetBlackboard: {output_key: origin, value: "${origin}"}
        - Loop: {items: "${items}", child: AlwaysSuccess}
    """,
    "params: {n: 2, attempts: 2, s: 0.5, limit: 1.0, ms: 10, by: 1.0, origin: [0, 0, 0], items: [1, 2]}\n",
)


def problems(tmp_path, overrides, text=TREE, name="tree.yaml"):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(LoadError) as info:
        load_tree(path, overrides)
    return [str(p) for p in info.value.problems]


@pytest.mark.parametrize(
    "overrides,node,message",
    [
        ({"n": -2}, "Repeat", "num_cycles must be 0 or more, or -1 for forever (got -2)"),
        ({"n": 1.5}, "Repeat", "port 'num_cycles': expected int, got float 1.5"),
        ({"n": 2**64}, "Repeat", f"port 'num_cycles': {2**64} is beyond a 64-bit integer"),
        ({"attempts": -5}, "Retry", "num_attempts must be 0 or more"),
        ({"attempts": -(2**63) - 1}, "Retry", "port 'num_attempts': -9223372036854775809 is beyond a 64-bit integer"),
        ({"s": math.inf}, "Wait", "port 'seconds': inf is not a finite number"),
        ({"s": -math.inf}, "Wait", "port 'seconds': -inf is not a finite number"),
        ({"s": math.nan}, "Wait", "port 'seconds': nan is not a finite number"),
        ({"limit": math.inf}, "Timeout", "port 'seconds': inf is not a finite number"),
        ({"ms": 2**63}, "Delay", "port 'delay_msec': 9223372036854775808 is beyond a 64-bit integer"),
        ({"by": math.inf}, "Increment", "port 'by': inf is not a finite number"),
        ({"origin": [math.nan, 0, 0]}, "SetBlackboard", "port 'value': nan is not a finite number"),
        ({"origin": {"at": [0, {"z": math.inf}]}}, "SetBlackboard", "port 'value': inf is not a finite number"),
        ({"items": [1, 2**70]}, "Loop", "port 'items': 1180591620717411303424 is beyond a 64-bit integer"),
    ],
)
def test_a_set_value_no_port_should_take_is_refused_naming_the_port_and_its_place(tmp_path, overrides, node, message):
    (found,) = problems(tmp_path, overrides)
    line = next(i for i, text in enumerate(TREE.splitlines(), 1) if f"- {node}:" in text)
    assert re.fullmatch(rf".*tree\.yaml:{line}:\d+: Sequence/{node}: .*", found), found
    assert message in found


def test_the_values_bt_cpp_allows_still_load_and_forever_runs_one_cycle_a_tick(tmp_path):
    edge = {"n": -1, "attempts": 0, "s": 0, "ms": 2**63 - 1, "by": -1e308, "origin": [-(2**63), 0.5, 1e-300]}
    (tmp_path / "t.yaml").write_text(TREE)
    assert load_tree(tmp_path / "t.yaml", edge).params["n"] == -1
    repeat = tree_text("Repeat: {num_cycles: '${n}', child: {Increment: {key: x}}}", "params: {n: 3}\n")
    h = Harness(repeat, tmp_path)
    assert h.tick() == Status.SUCCESS and h.blackboard["x"] == 3
    h = Harness(repeat, tmp_path, {"n": -1})
    assert h.tick(4) == Status.RUNNING and h.blackboard["x"] == 4


@pytest.mark.parametrize(
    "attribute,message",
    [
        ('<Wait seconds="inf"/>', "inf is not a finite number"),
        ('<Wait seconds="NaN"/>', "nan is not a finite number"),
        ('<Sleep msec="99999999999999999999"/>', "is beyond a 64-bit integer"),
        ('<SetBlackboard output_key="o" value="[1, .inf]"/>', "inf is not a finite number"),
    ],
)
def test_xml_attributes_are_held_to_the_same_bounds(tmp_path, attribute, message):
    text = f'<root BTCPP_format="4" main_tree_to_execute="T"><BehaviorTree ID="T">{attribute}</BehaviorTree></root>'
    (found,) = problems(tmp_path, None, text, "tree.xml")
    assert message in found and "tree.xml:1:" in found


def test_convert_looks_inside_lists_and_mappings_once_for_a_shared_part():
    shared = [0.0] * 1000
    deep = [shared] * 1000  # a million numbers, as YAML aliases would share them: looked at once
    assert convert(deep, list) is deep
    with pytest.raises(ValueError, match="inf is not a finite number"):
        convert({"a": [1, {"b": (2, math.inf)}]}, object)
    with pytest.raises(ValueError, match="not a finite number"):
        convert({math.nan: 1}, dict)
    assert convert(True, bool) is True and convert(2**63 - 1, int) == 2**63 - 1
    assert convert(3, float) == 3.0 and isinstance(convert(3, float), float)
    with pytest.raises(ValueError, match="beyond a 64-bit integer"):
        convert(10**400, float)  # float() of it would overflow
    with pytest.raises(ValueError, match="expected int"):
        convert_text("1e3", int)


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"force_n": math.inf}, "port 'force': inf is not a finite number"),
        ({"force_n": math.nan}, "port 'force': nan is not a finite number"),
        ({"force_n": 0.0}, "force must be a finite number in (0, 50.0], got 0.0"),
        ({"force_n": -3.0}, "force must be a finite number in (0, 50.0]"),
        ({"force_n": 51.0}, "force must be a finite number in (0, 50.0]"),
        ({"speed": 0.0}, "speed must be a finite number in (0, 0.25], got 0.0"),
        ({"speed": 0.3}, "speed must be a finite number in (0, 0.25]"),
        ({"speed": math.inf}, "port 'speed': inf is not a finite number"),
    ],
)
def test_the_draw_tree_refuses_a_force_or_speed_the_arm_would_refuse(overrides, message):
    with pytest.raises(LoadError) as info:
        load_tree("draw", overrides)
    (found,) = [str(p) for p in info.value.problems]
    assert message in found and "draw.yaml:" in found and "/DrawStroke: " in found


def test_the_draw_tree_loads_at_its_bounds_and_without_force_control_takes_no_force():
    assert load_tree("draw", {"force_n": 50.0, "speed": 0.25}).params["force_n"] == 50.0
    assert load_tree("draw", {"force_n": 0.0, "force_control": False}).params["force_n"] == 0.0
    with pytest.raises(LoadError, match="force must be a finite number in \\[0, 50.0\\]"):
        load_tree("draw", {"force_n": -1.0, "force_control": False})


@pytest.mark.parametrize("speed", [".inf", ".nan", "1.0e+400"])
def test_move_joints_refuses_a_speed_that_is_not_finite(tmp_path, speed):
    found = problems(tmp_path, None, tree_text(f"MoveJoints: {{goal: [0, 0, 0, 0, 0, 0], speed: {speed}}}"))
    assert any("port 'speed'" in p and "not a finite number" in p for p in found), found


def test_a_literal_remapped_into_a_subtree_is_checked_as_a_port_literal_is(tmp_path):
    text = tree_text(
        """
        SubTree: {id: wait_a_while, s: "${s}"}
        """,
        "params: {s: 0.5}\nsubtrees:\n  wait_a_while:\n    root:\n      Wait: {seconds: '{s}'}\n",
    )
    found = problems(tmp_path, {"s": math.inf}, text)
    assert any("tree.yaml:9:" in p and "SubTree: remap 's': inf is not a finite number" in p for p in found), found
    path = tmp_path / "tree.yaml"
    assert load_tree(path, {"s": 0.25}).params["s"] == 0.25  # a finite one still loads
