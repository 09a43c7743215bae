"""Per-tick cost of a 1,000-node tree loaded from YAML against the same tree built by hand in
plain py_trees, and the time to load and validate that YAML.

    python bench/tick.py [--ticks N] [--rounds R]

The tree: a ReactiveSequence of 9 ReactiveSequences of 10 ReactiveSequences of 10 leaves
(1,000 nodes); every leaf succeeds but the last, which keeps running, so every tick visits
every node. The two trees are ticked in alternating rounds and the median round is compared.
Goal: tick ratio shokunin/py_trees <= 1.3, load under 0.5 s.

Scripts: the same shape with every leaf a ScriptCondition (``count < limit``) under a
pre-condition (``_failureIf: stop``), the last an AlwaysRunning under the same pre-condition,
against the same tree written with Python leaves that read the same entries and decide the same.
Goal: ``script_tick_ratio`` <= 1.5.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import tempfile
import time
from pathlib import Path

import py_trees
import yaml
from py_trees.common import Status

from shokunin.runtime.build import build
from shokunin.runtime.context import RunContext
from shokunin.runtime.journal import Journal
from shokunin.runtime.loader import load_tree
from shokunin.runtime.node import Action, Condition
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register

GROUPS, SUBGROUPS, LEAVES = 9, 10, 10


def leaf_name(g: int, s: int, leaf: int) -> str:
    last = (g, s, leaf) == (GROUPS - 1, SUBGROUPS - 1, LEAVES - 1)
    return "AlwaysRunning" if last else "AlwaysSuccess"


@register
class BelowLimitUnlessStopped(Condition):
    """The Python leaf a script replaces: FAILURE when ``stop``, else ``count < limit``."""

    PORTS = (In("count", int), In("limit", int), In("stop", bool))

    def check(self) -> bool:
        return not self.get("stop") and self.get("count") < self.get("limit")


@register
class RunningUnlessStopped(Action):
    """RUNNING, or FAILURE when ``stop``."""

    PORTS = (In("stop", bool),)

    def update(self) -> Status:
        return Status.FAILURE if self.get("stop") else Status.RUNNING


PYTHON_LEAVES = {
    "AlwaysSuccess": {"BelowLimitUnlessStopped": {"count": "{count}", "limit": "{limit}", "stop": "{stop}"}},
    "AlwaysRunning": {"RunningUnlessStopped": {"stop": "{stop}"}},
}
SCRIPT_LEAVES = {
    "AlwaysSuccess": {"ScriptCondition": {"code": "count < limit", "_failureIf": "stop"}},
    "AlwaysRunning": {"AlwaysRunning": {"_failureIf": "stop"}},
}


def yaml_tree(leaves_as: dict | None = None) -> str:
    """The benchmark tree; with ``leaves_as``, each leaf type replaced by that node."""
    groups = []
    for g in range(GROUPS):
        subgroups = []
        for s in range(SUBGROUPS):
            leaves = [leaf(leaf_name(g, s, n), f"leaf{n}", leaves_as) for n in range(LEAVES)]
            subgroups.append({"ReactiveSequence": {"name": f"s{s}", "children": leaves}})
        groups.append({"ReactiveSequence": {"name": f"g{g}", "children": subgroups}})
    root = {"ReactiveSequence": {"name": "root", "children": groups}}
    if leaves_as is not None:  # the entries the leaves read, set first
        setup = {"Script": {"code": "count := 1; limit := 10; stop := false"}}
        root = {"Sequence": {"name": "top", "children": [setup, root]}}
    return yaml.safe_dump({"tree": "bench", "root": root})


def leaf(kind: str, name: str, leaves_as: dict | None) -> dict:
    if leaves_as is None:
        return {kind: {"name": name}}
    ((node_type, options),) = leaves_as[kind].items()
    return {node_type: {"name": name, **options}}


def plain_py_trees() -> py_trees.behaviour.Behaviour:
    def leaf(g: int, s: int, n: int) -> py_trees.behaviour.Behaviour:
        kind = py_trees.behaviours.Running if leaf_name(g, s, n) == "AlwaysRunning" else py_trees.behaviours.Success
        return kind(name=f"leaf{n}")

    return py_trees.composites.Sequence(
        "root",
        memory=False,
        children=[
            py_trees.composites.Sequence(
                f"g{g}",
                memory=False,
                children=[
                    py_trees.composites.Sequence(f"s{s}", memory=False, children=[leaf(g, s, n) for n in range(LEAVES)])
                    for s in range(SUBGROUPS)
                ],
            )
            for g in range(GROUPS)
        ],
    )


def per_tick_s(tree: py_trees.trees.BehaviourTree, ticks: int, journal: Journal | None = None) -> float:
    """Seconds a tick, each tick's events gathered into one journal write as the runner does."""
    start = time.perf_counter()
    for _ in range(ticks):
        with journal.batch() if journal is not None else contextlib.nullcontext():
            tree.tick()
    return (time.perf_counter() - start) / ticks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.yaml"
        path.write_text(yaml_tree())
        load_times = []
        for _ in range(5):
            start = time.perf_counter()
            spec = load_tree(path)
            load_times.append(time.perf_counter() - start)
        load_s = statistics.median(load_times)
        nodes = sum(1 for _ in spec.root.walk())
        print(f"tree: {nodes} nodes; load + validate: {load_s * 1000:.1f} ms (median of 5)")

        start = time.perf_counter()
        shokunin_root = build(spec, RunContext())
        build_s = time.perf_counter() - start
        journaled = RunContext()
        journal = Journal(Path(folder) / "journal.jsonl")
        journaled.status_listeners.append(lambda node, status: journal.status(node.path, status.name))
        trees = {
            "py_trees": py_trees.trees.BehaviourTree(plain_py_trees()),
            "shokunin": py_trees.trees.BehaviourTree(shokunin_root),
            "shokunin+journal": py_trees.trees.BehaviourTree(build(spec, journaled)),
        }
        journals = {"shokunin+journal": journal}
        for name, tree in trees.items():
            per_tick_s(tree, 20, journals.get(name))  # warm up; the first ticks also start every node
        rounds: dict[str, list[float]] = {name: [] for name in trees}
        for r in range(args.rounds):
            for name, tree in trees.items():
                rounds[name].append(per_tick_s(tree, args.ticks, journals.get(name)))
            print(f"round {r + 1}: " + "  ".join(f"{n} {rounds[n][-1] * 1e3:.3f} ms" for n in trees))
        journal.close()

        script_rounds = {"python leaves": [], "scripts": []}
        script_trees = {}
        for name, leaves_as in (("python leaves", PYTHON_LEAVES), ("scripts", SCRIPT_LEAVES)):
            tree_path = Path(folder) / f"{name.replace(' ', '_')}.yaml"
            tree_path.write_text(yaml_tree(leaves_as))
            script_trees[name] = py_trees.trees.BehaviourTree(build(load_tree(tree_path), RunContext()))
            per_tick_s(script_trees[name], 20)
        for _ in range(args.rounds):
            for name, tree in script_trees.items():
                script_rounds[name].append(per_tick_s(tree, args.ticks))
        for name, tree in script_trees.items():
            assert tree.root.status == Status.RUNNING, f"{name}: the tree should keep running"

    median = {name: statistics.median(times) for name, times in rounds.items()}
    script_median = {name: statistics.median(times) for name, times in script_rounds.items()}
    script_ratio = script_median["scripts"] / script_median["python leaves"]
    ratio = median["shokunin"] / median["py_trees"]
    ratio_journal = median["shokunin+journal"] / median["py_trees"]
    print(
        f"per tick: py_trees {median['py_trees'] * 1e3:.3f} ms, shokunin {median['shokunin'] * 1e3:.3f} ms "
        f"-> ratio {ratio:.3f} (goal <= 1.3); with journal {ratio_journal:.3f}"
    )
    print(f"load {load_s:.3f} s (goal < 0.5 s), build {build_s:.3f} s")
    print(
        f"scripts and pre-conditions on every leaf: {script_median['scripts'] * 1e3:.3f} ms a tick, the same with"
        f" Python leaves {script_median['python leaves'] * 1e3:.3f} ms -> ratio {script_ratio:.3f} (goal <= 1.5)"
    )
    result = {
        "nodes": nodes,
        "tick_ratio_vs_py_trees": round(ratio, 4),
        "tick_ratio_with_journal": round(ratio_journal, 4),
        "us_per_node": round(median["shokunin"] / nodes * 1e6, 4),
        "py_trees_us_per_node": round(median["py_trees"] / nodes * 1e6, 4),
        "load_s": round(load_s, 4),
        "build_s": round(build_s, 4),
        "script_tick_ratio": round(script_ratio, 4),
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
