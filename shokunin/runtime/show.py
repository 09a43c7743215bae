"""Printing a loaded tree: ASCII with ports, Graphviz dot (py_trees' renderer), BT.CPP XML."""

from __future__ import annotations

import py_trees

from shokunin.runtime.btcpp_xml import attribute_text, to_xml
from shokunin.runtime.build import build
from shokunin.runtime.context import RunContext
from shokunin.runtime.loader import NodeSpec, TreeSpec

FORMATS = ("ascii", "dot", "btcpp-xml")


def _label(spec: NodeSpec) -> str:
    head = spec.type if spec.name == spec.type else f'{spec.type} "{spec.name}"'
    if spec.subtree is not None:
        head += f" -> {spec.subtree.file or spec.subtree.id}"
        settings = dict(spec.subtree.remaps)
    else:
        settings = {name: b.written for name, b in spec.ports.items() if b.given}
    return head + "".join(f"  {name}={attribute_text(value)}" for name, value in settings.items())


def ascii_tree(tree: TreeSpec) -> str:
    lines = [f"{tree.id}: {tree.description}" if tree.description else tree.id]

    def walk(spec: NodeSpec, prefix: str, last: bool) -> None:
        lines.append(f"{prefix}{'└── ' if last else '├── '}{_label(spec)}")
        inner = prefix + ("    " if last else "│   ")
        for i, child in enumerate(spec.children):
            walk(child, inner, i == len(spec.children) - 1)

    walk(tree.root, "", True)
    return "\n".join(lines) + "\n"


def render(tree: TreeSpec, fmt: str) -> str:
    if fmt == "ascii":
        return ascii_tree(tree)
    if fmt == "dot":
        graph = py_trees.display.dot_tree(build(tree, RunContext()), with_blackboard_variables=False)
        return graph.to_string()
    if fmt == "btcpp-xml":
        return to_xml(tree)
    raise ValueError(f"unknown format {fmt!r} (expected one of {', '.join(FORMATS)})")
