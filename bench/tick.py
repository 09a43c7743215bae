"""Per-tick cost of a 1,000-node tree loaded from YAML against the same tree built by hand in
plain py_trees, and the time to load and validate that YAML.

    python bench/tick.py [--ticks N] [--rounds R]

The tree: a ReactiveSequence of 9 ReactiveSequences of 10 ReactiveSequences of 10 leaves
(1,000 nodes); every leaf succeeds but the last, which keeps running, so every tick visits
every node. The two trees are ticked in alternating rounds and the median round is compared.
Goal: tick ratio shokunin/py_trees <= 1.3, load under 0.5 s.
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

from shokunin.runtime.build import build
from shokunin.runtime.context import RunContext
from shokunin.runtime.journal import Journal
from shokunin.runtime.loader import load_tree

GROUPS, SUBGROUPS, LEAVES = 9, 10, 10


def leaf_name(g: int, s: int, leaf: int) -> str:
    last = (g, s, leaf) == (GROUPS - 1, SUBGROUPS - 1, LEAVES - 1)
    return "AlwaysRunning" if last else "AlwaysSuccess"


def yaml_tree() -> str:
    groups = []
    for g in range(GROUPS):
        subgroups = []
        for s in range(SUBGROUPS):
            leaves = [{leaf_name(g, s, leaf): {"name": f"leaf{leaf}"}} for leaf in range(LEAVES)]
            subgroups.append({"ReactiveSequence": {"name": f"s{s}", "children": leaves}})
        groups.append({"ReactiveSequence": {"name": f"g{g}", "children": subgroups}})
    return yaml.safe_dump({"tree": "bench", "root": {"ReactiveSequence": {"name": "root", "children": groups}}})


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

    median = {name: statistics.median(times) for name, times in rounds.items()}
    ratio = median["shokunin"] / median["py_trees"]
    ratio_journal = median["shokunin+journal"] / median["py_trees"]
    print(
        f"per tick: py_trees {median['py_trees'] * 1e3:.3f} ms, shokunin {median['shokunin'] * 1e3:.3f} ms "
        f"-> ratio {ratio:.3f} (goal <= 1.3); with journal {ratio_journal:.3f}"
    )
    print(f"load {load_s:.3f} s (goal < 0.5 s), build {build_s:.3f} s")
    result = {
        "nodes": nodes,
        "tick_ratio_vs_py_trees": round(ratio, 4),
        "tick_ratio_with_journal": round(ratio_journal, 4),
        "us_per_node": round(median["shokunin"] / nodes * 1e6, 4),
        "py_trees_us_per_node": round(median["py_trees"] / nodes * 1e6, 4),
        "load_s": round(load_s, 4),
        "build_s": round(build_s, 4),
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
