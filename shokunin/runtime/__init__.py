"""The behavior-tree runtime: load a tree, build it, tick it; write nodes of your own.

    from shokunin.runtime import load_tree, run_tree
    result = run_tree(load_tree("my_tree.yaml"))

A node of your own is a class with static ports, registered by name (docs/python.md):

    from shokunin.runtime import Action, In, Status, register

    @register
    class Greet(Action):
        \"\"\"Log a greeting; SUCCESS.\"\"\"
        PORTS = (In("who", str, "world", "whom to greet"),)
        def update(self) -> Status:
            self.context.emit("log", node=self.path, message=f"hello, {self.get('who')}")
            return Status.SUCCESS

The runtime knows no robot cell: devices and models reach nodes through ``context.resources``
(:class:`Resources`), which the caller of :func:`run_tree` provides.
"""

from py_trees.common import Status

from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.build import build
from shokunin.runtime.context import NoResources, Resources, RunContext
from shokunin.runtime.errors import LoadError, PortError, ShokuninError
from shokunin.runtime.loader import TreeSpec, load_tree
from shokunin.runtime.node import Action, Condition, Node
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import load_nodes, register
from shokunin.runtime.runner import RunResult, run_tree

__all__ = [
    "Action",
    "AsyncAction",
    "Condition",
    "In",
    "InOut",
    "LoadError",
    "NoResources",
    "Node",
    "Out",
    "PortError",
    "Resources",
    "RunContext",
    "RunResult",
    "ShokuninError",
    "Status",
    "TreeSpec",
    "build",
    "load_nodes",
    "load_tree",
    "register",
    "run_tree",
]
