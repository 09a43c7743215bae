"""The node registry: the only place a tree's node types come from.

Loading a tree never imports or runs code named in it; a node type is a name looked up here.
Leaves register themselves with :func:`register` when their module is imported. The runtime's
own nodes (controls, decorators, generic leaves) are always there; every other node module is
named by a Python entry point in the group ``shokunin.nodes`` — shokunin's workflow nodes as
much as a user's package — and all are imported on first use, so ``shokunin nodes`` and the
loader see the same set.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from shokunin.runtime.errors import ShokuninError

ENTRY_POINT_GROUP = "shokunin.nodes"
_RUNTIME_MODULES = (
    "shokunin.runtime.controls",
    "shokunin.runtime.decorators",
    "shokunin.runtime.leaves",
    "shokunin.runtime.compare",
)
_NODES: dict[str, type] = {}
_loaded = False


def register(cls: type) -> type:
    """Class decorator: make ``cls`` usable in trees under its class name."""
    name = cls.__name__
    if name in _NODES and _NODES[name] is not cls:
        raise ValueError(f"node type {name!r} is already registered by {_NODES[name].__module__}")
    _NODES[name] = cls
    return cls


def _load_builtins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in _RUNTIME_MODULES:
        importlib.import_module(module)
    for entry in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            entry.load()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is named, not a traceback
            raise ShokuninError(
                f"node plug-in {entry.name!r} ({entry.value}) failed to load: {type(exc).__name__}: {exc}"
            ) from exc


def load_nodes(module: str) -> None:
    """Import a module so that its nodes register (``--nodes``: a user's nodes that no entry
    point names): a module name on the path (``my_robot.nodes``) or a Python file
    (``nodes/my_nodes.py``); a clear error when it cannot be imported."""
    _load_builtins()
    try:
        if module.endswith(".py"):
            path = Path(module).resolve()
            name = f"shokunin_nodes_{path.stem}"  # its own name: a file called json.py shadows nothing
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or not path.is_file():
                raise FileNotFoundError(f"no such file: {module}")
            loaded = importlib.util.module_from_spec(spec)
            sys.modules[name] = loaded
            spec.loader.exec_module(loaded)
        else:
            importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - named, not a traceback
        raise ShokuninError(f"--nodes {module}: cannot import it: {type(exc).__name__}: {exc}") from exc


def node_class(name: str) -> type | None:
    """The registered class for node type ``name``, or None."""
    _load_builtins()
    return _NODES.get(name)


def node_types() -> list[str]:
    _load_builtins()
    return sorted(_NODES)


def catalogue() -> list[dict[str, Any]]:
    """Every registered node as data: type, kind, ports and doc."""
    _load_builtins()
    return [
        {
            "type": name,
            "kind": cls.KIND,
            "ports": [port.describe() for port in cls.PORTS],
            "doc": inspect.getdoc(cls) or "",
            "module": cls.__module__,
        }
        for name, cls in sorted(_NODES.items())
    ]
