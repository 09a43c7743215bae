"""Printing a loaded tree: ASCII with ports, Graphviz (dot text, or SVG/PNG drawn by Graphviz),
BT.CPP XML."""

from __future__ import annotations

import pydot

from shokunin.runtime.btcpp_xml import attribute_text, to_xml
from shokunin.runtime.errors import ShokuninError
from shokunin.runtime.loader import NodeSpec, TreeSpec

FORMATS = ("ascii", "dot", "svg", "png", "btcpp-xml")
DRAWN = ("svg", "png")  # formats Graphviz draws from the dot graph
BINARY = ("png",)  # formats that are not text, so never written to a terminal
SHAPES = {  # the shapes Groot and py_trees draw: controls as boxes, decorators as octagons, leaves rounded
    "control": ("box", "lightgrey"),
    "decorator": ("octagon", "lightyellow"),
    "subtree": ("box3d", "lightblue"),
    "action": ("box", "white"),
    "condition": ("ellipse", "white"),
}


def _label(spec: NodeSpec) -> str:
    head = spec.type if spec.name == spec.type else f'{spec.type} "{spec.name}"'
    if spec.subtree is not None:
        head += f" -> {spec.subtree.file or spec.subtree.id}"
        settings = dict(spec.subtree.remaps)
    else:
        settings = {name: b.written for name, b in spec.ports.items() if b.given}
    settings.update({name: script.text for name, script in spec.conditions.items()})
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


def dot_graph(tree: TreeSpec) -> pydot.Dot:
    """The tree as a Graphviz graph named after it: one box per node (its name, and its type
    where the name differs), parents above their children in order."""
    graph = pydot.Dot(graph_name=f'"{tree.id}"', graph_type="digraph", ordering="out", rankdir="TB")
    graph.set_node_defaults(fontname="sans-serif", fontsize="11", style="filled,rounded")

    def add(spec: NodeSpec, number: list[int]) -> str:
        number[0] += 1
        node_id = f"n{number[0]}"
        shape, colour = SHAPES[spec.cls.KIND]
        label = spec.name if spec.name == spec.type else f"{spec.name}\\n({spec.type})"  # dot's line break
        graph.add_node(pydot.Node(node_id, label=f'"{_dot_text(label)}"', shape=shape, fillcolor=colour))
        for child in spec.children:
            graph.add_edge(pydot.Edge(node_id, add(child, number)))
        return node_id

    add(tree.root, [0])
    return graph


def _dot_text(text: str) -> str:
    return text.replace('"', '\\"')


def render(tree: TreeSpec, fmt: str) -> str | bytes:
    """The tree in ``fmt`` (one of FORMATS): text, or the bytes of an SVG or PNG drawing."""
    if fmt == "ascii":
        return ascii_tree(tree)
    if fmt == "dot":
        return dot_graph(tree).to_string()
    if fmt in DRAWN:
        try:
            return dot_graph(tree).create(prog="dot", format=fmt)
        except (FileNotFoundError, OSError) as exc:  # pydot raises these when Graphviz is not installed
            raise ShokuninError(
                f"--format {fmt} needs Graphviz's `dot` program (Debian/Ubuntu: apt-get install graphviz); "
                f"--format dot prints the graph as text ({exc})"
            ) from None
    if fmt == "btcpp-xml":
        return to_xml(tree)
    raise ValueError(f"unknown format {fmt!r} (expected one of {', '.join(FORMATS)})")
