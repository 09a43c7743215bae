"""What the runtime's split into modules (issue 40, item 3) must keep: a failing node is still
named through the condition wrapper, and loading frees the file as soon as its spec is made."""

import gc
import io

from py_trees.common import Status

from shokunin.runtime.document import Item
from shokunin.runtime.loader import load_tree
from shokunin.runtime.node import Action, Conditioned
from shokunin.runtime.registry import node_class, register
from shokunin.runtime.runner import run_tree

if node_class("Explode") is None:

    @register
    class Explode(Action):
        """Test leaf: raises as it ticks."""

        def update(self) -> Status:
            raise RuntimeError("boom")


def run(tmp_path, root: str):
    (tmp_path / "t.yaml").write_text(f"tree: t\nroot:\n  Sequence:\n    children:\n{root}")
    return run_tree(load_tree(tmp_path / "t.yaml"), stream=io.StringIO())


def test_a_node_under_conditions_that_raises_is_named_in_the_fault(tmp_path):
    result = run(tmp_path, "      - AlwaysSuccess\n      - Explode: {_skipIf: 'false', _onHalted: 'x := 1'}\n")
    assert (result.status, result.message) == ("FAULT", "Sequence/Explode: RuntimeError: boom")


def test_a_condition_that_fails_to_run_names_its_node_and_script(tmp_path):
    result = run(tmp_path, "      - AlwaysSuccess: {_onSuccess: 'x := nowhere + 1'}\n")
    assert result.status == "FAULT"
    assert result.message.startswith("Sequence/AlwaysSuccess: ScriptError: Sequence/AlwaysSuccess: _onSuccess")


def test_the_conditions_tick_the_node_through_one_wrapper(tmp_path):
    from shokunin.runtime.build import build
    from shokunin.runtime.context import RunContext

    (tmp_path / "t.yaml").write_text("tree: t\nroot: {AlwaysSuccess: {_skipIf: 'false', _onHalted: 'x := 1'}}\n")
    root = build(load_tree(tmp_path / "t.yaml"), RunContext())
    assert isinstance(root.tick.__self__, Conditioned) and root.stop.__self__ is root.tick.__self__


def test_loading_leaves_no_cycle_for_the_collector(tmp_path):
    """The located values of a file go as soon as its spec is made, by reference counting: a
    cycle among the stages would keep them all for the collector, slowing every load after."""
    (tmp_path / "t.yaml").write_text(
        "tree: t\nparams: {n: 2}\nsubtrees:\n  leaf: {root: {Script: {code: 'v := {v} + ${n}'}}}\n"
        "root:\n  Sequence:\n    children:\n" + "      - SubTree: {id: leaf, v: '{count}'}\n" * 20
    )
    enabled = gc.isenabled()
    gc.disable()
    try:
        before = sum(type(o) is Item for o in gc.get_objects())
        spec = load_tree(tmp_path / "t.yaml")
        assert sum(type(o) is Item for o in gc.get_objects()) == before
    finally:
        if enabled:
            gc.enable()
    assert len(spec.root.children) == 20
