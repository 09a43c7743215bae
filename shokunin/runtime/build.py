"""Turning a loaded :class:`~shokunin.runtime.loader.TreeSpec` into live py_trees behaviours."""

from __future__ import annotations

from py_trees.behaviour import Behaviour

from shokunin.runtime.context import RunContext
from shokunin.runtime.loader import NodeSpec, TreeSpec


def build(tree: TreeSpec, context: RunContext) -> Behaviour:
    """Instantiate every node of ``tree`` and bind it to ``context``; returns the root."""
    return _build(tree.root, context)


def _build(spec: NodeSpec, context: RunContext) -> Behaviour:
    children = [_build(child, context) for child in spec.children]
    most = spec.cls.CHILDREN[1]
    if most == 0:
        behaviour = spec.cls(spec.name)
    elif most == 1:
        behaviour = spec.cls(spec.name, children[0])
    else:
        behaviour = spec.cls(spec.name, children)
    behaviour.bind(spec.path, spec.ports, context)
    if spec.conditions:
        behaviour.add_conditions(spec.conditions)
    if spec.subtree is not None:
        for key, value in spec.subtree.seeds.items():  # BT.CPP sets literal remaps once, at creation
            context.blackboard.write(key, value)
    return behaviour
