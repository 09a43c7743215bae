"""Property tests: whatever YAML or XML the loader is given, it loads or raises its own error
with a location, never another exception, and never hangs (hypothesis' deadline)."""

import os
import string

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shokunin.runtime.build import build
from shokunin.runtime.context import RunContext
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.registry import catalogue

NODES = catalogue()
NODE_TYPES = [n["type"] for n in NODES] + ["Sequnce", "Nope"]
PORT_NAMES = sorted({p["name"] for n in NODES for p in n["ports"]}) + [
    "name",
    "children",
    "child",
    "id",
    "file",
    "bogus",
]

VALID = """tree: demo
params:
  n: 3
subtrees:
  bump:
    root:
      Sequence:
        children:
          - Increment: {key: target, by: 2}
          - Log: {message: "bumped {{x}}"}
root:
  Sequence:
    name: main
    children:
      - SetBlackboard: {output_key: count, value: 0}
      - Retry:
          num_attempts: ${n}
          child:
            Fallback:
              children:
                - SubTree: {id: bump, target: "{count}"}
                - Timeout: {seconds: 1.5, child: {Wait: {seconds: 0.1}}}
      - Parallel: {success_count: 1, children: [AlwaysSuccess, AlwaysRunning]}
      - Compare: {key: count, op: ">=", value: 3}
"""

VALID_XML = """<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="main">
      <SetBlackboard value="0" output_key="count"/>
      <RetryUntilSuccessful num_attempts="3"><SubTree ID="Bump" target="{count}"/></RetryUntilSuccessful>
      <Timeout msec="500"><Sleep msec="10"/></Timeout>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Bump"><Increment key="target"/></BehaviorTree>
</root>
"""

# SHOKUNIN_FUZZ_EXAMPLES=5000 runs a longer search than CI's default.
FUZZ = settings(
    max_examples=int(os.environ.get("SHOKUNIN_FUZZ_EXAMPLES", 150)),
    deadline=2000,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def check_loads_or_reports(path, text, overrides=None):
    path.write_text(text, encoding="utf-8")
    try:
        spec = load_tree(path, overrides)
    except LoadError as exc:
        assert exc.problems
        for problem in exc.problems:
            assert problem.message
            assert str(problem.location).startswith(str(path)) or problem.location.file.startswith("--set")
            if problem.location.file == str(path):
                assert problem.location.line >= 1
    else:
        build(spec, RunContext())  # what loads also builds


@FUZZ
@given(st.text(alphabet=string.printable + "{}[]:-&*!|>'\"%@`$\u00e9\u4e2d", max_size=400))
def test_random_text(tmp_path, text):
    check_loads_or_reports(tmp_path / "t.yaml", text)


@st.composite
def mutations(draw, source):
    text = source
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        chunk = draw(st.text(alphabet=" \n:{}[]-,\"'$#&*!<>/=0123456789abcxyz", min_size=1, max_size=6))
        if op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 20)) :]
        elif op == "insert":
            text = text[:i] + chunk + text[i:]
        elif op == "replace":
            text = text[:i] + chunk + text[i + len(chunk) :]
        else:
            j = draw(st.integers(i, min(len(text), i + 80)))
            text = text[:j] + text[i:j] + text[j:]
    return text


@FUZZ
@given(mutations(VALID))
def test_mutated_yaml_tree(tmp_path, text):
    check_loads_or_reports(tmp_path / "t.yaml", text)


@FUZZ
@given(mutations(VALID_XML))
def test_mutated_xml_tree(tmp_path, text):
    check_loads_or_reports(tmp_path / "t.xml", text)


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True),
    st.text(max_size=12),
    st.sampled_from(["{count}", "{a.b}", "${n}", "${zz}", "{{", "{", "-1", "==", "3", "bump", "t.yaml"]),
)


def node_trees():
    def extend(children):
        options = st.dictionaries(
            st.sampled_from(PORT_NAMES), st.one_of(scalars, children, st.lists(children, max_size=3)), max_size=4
        )
        return st.one_of(
            st.dictionaries(st.sampled_from(NODE_TYPES), options, min_size=1, max_size=2),
            st.sampled_from(NODE_TYPES),
            st.lists(children, max_size=2),
        )

    return st.recursive(scalars, extend, max_leaves=25)


@FUZZ
@given(node_trees(), st.dictionaries(st.sampled_from(["n", "m", "zz"]), scalars, max_size=2))
def test_random_node_structures(tmp_path, root, overrides):
    text = yaml.safe_dump(
        {"tree": "fuzz", "params": {"n": 3, "m": "x"}, "subtrees": {"bump": {"root": root}}, "root": root}
    )
    check_loads_or_reports(tmp_path / "t.yaml", text, overrides)
