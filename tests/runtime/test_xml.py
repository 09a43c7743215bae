"""BehaviorTree.CPP v4 XML: trees written for BT.CPP/Groot2 run here, and shokunin exports them."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.btcpp_xml import to_xml
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import BUILTIN_TREES, load_tree

GROOT_TREE = """<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <SetBlackboard value="0" output_key="count"/>
      <RetryUntilSuccessful num_attempts="5">
        <SubTree ID="Bump" target="{count}"/>
      </RetryUntilSuccessful>
      <Timeout msec="500">
        <Sleep msec="10"/>
      </Timeout>
      <Action ID="Compare" key="count" op="==" value="3"/>
      <AlwaysSuccess/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Bump">
    <Sequence>
      <Increment key="target"/>
      <Compare key="target" op="&gt;=" value="3"/>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="Increment"><inout_port name="key"/></Action>
  </TreeNodesModel>
</root>
"""


def test_a_btcpp_v4_tree_runs_unchanged(tmp_path):
    h = Harness(GROOT_TREE, tmp_path, name="tree.xml")
    spec = h.spec
    assert spec.id == "Main"
    assert spec.root.children[1].type == "Retry"
    assert spec.root.children[2].ports["seconds"].literal == 0.5
    for _ in range(100):
        h.now += 0.005
        if h.tick() != Status.RUNNING:
            break
    assert h.root.status == Status.SUCCESS
    assert h.blackboard["count"] == 3


def test_xml_errors_carry_line_numbers_and_all_are_reported(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text(
        GROOT_TREE.replace("<AlwaysSuccess/>", "<AlwaysSucess/>").replace('num_attempts="5"', 'num_attempts="five"')
    )
    with pytest.raises(LoadError) as info:
        load_tree(path)
    text = str(info.value)
    assert f"{path}:6:7: main/Retry: port 'num_attempts': expected int, got 'five'" in text
    assert f"{path}:13:7: main/AlwaysSucess: unknown node type 'AlwaysSucess' (expected AlwaysSuccess)" in text


@pytest.mark.parametrize(
    "text,expected",
    [
        ("<root><BehaviorTree ID='A'><Sequence></BehaviorTree></root>", "XML syntax: mismatched tag"),
        ("<tree/>", "expected <root"),
        ("<root BTCPP_format='3'><BehaviorTree ID='A'><AlwaysSuccess/></BehaviorTree></root>", "BTCPP_format '3'"),
        (
            "<root><BehaviorTree ID='A'><Inverter><AlwaysSuccess/><AlwaysSuccess/></Inverter></BehaviorTree></root>",
            "takes exactly one child",
        ),
        (
            "<root><BehaviorTree ID='A'><Timeout msec='soon'><AlwaysSuccess/></Timeout></BehaviorTree></root>",
            "msec must be a positive number",
        ),
        (
            "<root><BehaviorTree ID='A'><Timeout msec='-5'><AlwaysSuccess/></Timeout></BehaviorTree></root>",
            "msec must be a positive number",
        ),
        (
            "<root><BehaviorTree ID='A'><AlwaysSuccess/></BehaviorTree>"
            "<BehaviorTree ID='A'><AlwaysFailure/></BehaviorTree></root>",
            "a second <BehaviorTree> with ID 'A'",
        ),
        (
            "<root><BehaviorTree ID='A'><AlwaysSuccess/></BehaviorTree>"
            "<BehaviorTree ID='B'><AlwaysSuccess/></BehaviorTree></root>",
            "several trees \\(A, B\\) and no main_tree_to_execute",
        ),
        (
            "<root><BehaviorTree ID='A'><Sequence><SubTree ID='A'/></Sequence></BehaviorTree></root>",
            "subtree 'A' includes itself",
        ),
        ("<root><include path='x.xml'/></root>", "no <BehaviorTree> in the file"),
        (
            "<root><include ros_pkg='p' path='x.xml'/><BehaviorTree ID='A'><AlwaysSuccess/></BehaviorTree></root>",
            "no ros_pkg",
        ),
    ],
)
def test_bad_xml_is_a_clear_load_error(tmp_path, text, expected):
    path = tmp_path / "t.xml"
    path.write_text(text)
    with pytest.raises(LoadError, match=expected):
        load_tree(path)


YAML_TREE = tree_text(
    """
    Sequence:
      name: draw-all
      children:
        - SetBlackboard: {output_key: n, value: [1, 2]}
        - Retry:
            num_attempts: 3
            child:
              Fallback:
                children:
                  - SubTree: {id: pick, target: "{n}"}
                  - Log: {message: "no {{luck}}"}
        - Timeout: {seconds: 1.5, child: {Wait: {seconds: 0.25}}}
        - Parallel: {success_count: 1, children: [AlwaysSuccess, AlwaysRunning]}
        - Compare: {key: n, op: "!=", value: 2}
    """,
    """
    subtrees:
      pick:
        root:
          Sequence:
            children:
              - Increment: {key: count, by: 2}
              - SetBlackboard: {output_key: target, value: "{count}"}
    """,
)


def structure(spec):
    return [
        (
            n.type,
            n.name,
            n.path,
            {k: (b.key, b.literal) for k, b in n.ports.items()},
            n.subtree.remaps if n.subtree else None,
        )
        for n in spec.root.walk()
    ]


def test_export_is_btcpp_v4_with_a_node_model_and_loads_back_to_the_same_tree(tmp_path):
    (tmp_path / "t.yaml").write_text(YAML_TREE)
    spec = load_tree(tmp_path / "t.yaml")
    xml_text = to_xml(spec)
    root = ET.fromstring(xml_text)
    assert root.get("BTCPP_format") == "4" and root.get("main_tree_to_execute") == "t"
    assert {bt.get("ID") for bt in root.findall("BehaviorTree")} == {"t", "pick"}
    assert root.find(".//RetryUntilSuccessful").get("num_attempts") == "3"
    assert root.find(".//Timeout").get("msec") == "1500"
    model = {node.get("ID"): node for node in root.find("TreeNodesModel")}
    assert set(model) == {"Increment", "Log", "Wait", "AlwaysRunning", "Compare"}  # BT.CPP has the others
    assert model["Compare"].tag == "Condition"
    increment_ports = {p.get("name"): (p.tag, p.get("type"), p.get("default")) for p in model["Increment"]}
    assert increment_ports == {"key": ("inout_port", "double", None), "by": ("input_port", "double", "1.0")}
    (tmp_path / "t.xml").write_text(xml_text)
    assert structure(load_tree(tmp_path / "t.xml")) == structure(spec)


def test_export_keeps_apart_subtrees_that_share_an_id(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.yaml").write_text("tree: part\nroot: {Increment: {key: n}}\n")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x.yaml").write_text("tree: part\nroot: {Timeout: {seconds: 0.0004, child: AlwaysSuccess}}\n")
    (tmp_path / "main.yaml").write_text(
        tree_text("""
        Sequence:
          children:
            - SubTree: {file: a/x.yaml, name: one}
            - SubTree: {file: b/x.yaml, name: two}
            - SubTree: {file: a/x.yaml, name: three}
        """).replace("tree: t", "tree: part")
    )
    xml_text = to_xml(load_tree(tmp_path / "main.yaml"))
    root = ET.fromstring(xml_text)
    assert [bt.get("ID") for bt in root.findall("BehaviorTree")] == ["part", "part_2", "part_3"]
    assert [s.get("ID") for s in root.iter("SubTree")] == ["part_2", "part_3", "part_2"]
    assert root.find(".//Timeout").get("msec") == "1"  # whole milliseconds, never 0
    (tmp_path / "main.xml").write_text(xml_text)
    assert [n.type for n in load_tree(tmp_path / "main.xml").root.walk()] == [
        "Sequence",
        "SubTree",
        "Increment",
        "SubTree",
        "Timeout",
        "AlwaysSuccess",
        "SubTree",
        "Increment",
    ]


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PLUG_IN = EXAMPLES / "shokunin_battery" / "shokunin_battery"
TREES = {**{p.stem: p for p in BUILTIN_TREES.glob("*.yaml")}, "tidy": EXAMPLES / "tidy.yaml"}


def with_plug_in(*args: str) -> subprocess.CompletedProcess:
    """The CLI with the example plug-in's nodes (in a process of its own: they stay out of this one's registry)."""
    command = [sys.executable, "-m", "shokunin.cli", *args, "--nodes", str(PLUG_IN / "nodes.py")]
    return subprocess.run(command, capture_output=True, text=True)


def plug_in_export() -> str:
    shown = with_plug_in("show", str(PLUG_IN / "trees" / "battery.yaml"), "--format", "btcpp-xml")
    assert shown.returncode == 0, shown.stderr
    return shown.stdout


@pytest.mark.parametrize("name", sorted(TREES))
def test_every_built_in_and_example_tree_loads_back_from_its_export(tmp_path, name):
    spec = load_tree(TREES[name])
    (tmp_path / f"{name}.xml").write_text(to_xml(spec))
    assert structure(load_tree(tmp_path / f"{name}.xml")) == structure(spec)


def test_the_plug_in_tree_loads_back_from_its_export(tmp_path):
    (tmp_path / "battery.xml").write_text(plug_in_export())
    original = with_plug_in("show", str(PLUG_IN / "trees" / "battery.yaml"))
    back = with_plug_in("show", str(tmp_path / "battery.xml"))
    assert back.returncode == 0, back.stderr
    assert back.stdout.splitlines()[1:] == original.stdout.splitlines()[1:]  # all but the file's name


def btcpp_trees(xml_text: str, model: bool = True) -> list[str]:
    """The trees BehaviorTree.CPP 4's own parser registers from ``xml_text``, its checks passed,
    knowing of shokunin's nodes only what the TreeNodesModel names (with the model's kinds)."""
    bt = pytest.importorskip("behaviortreepy")
    factory = bt.BehaviorTreeFactory()
    register = {
        "Action": factory.register_simple_action,
        "Condition": factory.register_simple_condition,
        "Decorator": factory.register_simple_decorator,
    }
    for node in ET.fromstring(xml_text).find("TreeNodesModel") if model else []:
        register[node.tag](node.get("ID"), lambda *_: bt.NodeStatus.SUCCESS)
    factory.register_behavior_tree_from_text(xml_text)
    return sorted(factory.registered_behavior_trees())


@pytest.mark.parametrize("name", sorted(TREES) + ["battery"])
def test_every_export_passes_behaviortree_cpps_parser_with_its_node_model(name):
    xml_text = plug_in_export() if name == "battery" else to_xml(load_tree(TREES[name]))
    ids = sorted(tree.get("ID") for tree in ET.fromstring(xml_text).iter("BehaviorTree"))
    assert btcpp_trees(xml_text) == ids
    with pytest.raises(Exception, match="Node not recognized"):  # the model is what made them known
        btcpp_trees(xml_text, model=False)


def test_a_tree_of_btcpp_nodes_runs_in_behaviortree_cpp_as_here(tmp_path):
    bt = pytest.importorskip("behaviortreepy")
    here = Harness(
        tree_text("""
        Sequence:
          children:
            - SetBlackboard: {output_key: greeting, value: hello}
            - Fallback:
                children:
                  - Inverter: {child: AlwaysSuccess}
                  - Retry: {num_attempts: 3, child: {ForceSuccess: {child: AlwaysFailure}}}
            - Sleep: {msec: 1}
        """),
        tmp_path,
    )
    factory = bt.BehaviorTreeFactory()
    factory.register_behavior_tree_from_text(to_xml(here.spec))
    assert factory.create_tree(here.spec.id).tick_while_running() == bt.NodeStatus.SUCCESS
    assert here.tick() == Status.RUNNING  # asleep
    here.now = 0.002
    assert here.tick() == Status.SUCCESS
