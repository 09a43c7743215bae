"""The node registry: the only place a tree's node types come from.

Loading a tree never imports or runs code named in it; a node type is a name looked up here.
Leaves register themselves with :func:`register` at import; the built-in modules are imported on
first use, so ``shokunin nodes`` and the loader see the same set.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

_NODES: dict[str, type] = {}
_BUILTIN_MODULES = ("shokunin.controls", "shokunin.decorators", "shokunin.actions", "shokunin.conditions")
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
    if not _loaded:
        _loaded = True
        for module in _BUILTIN_MODULES:
            importlib.import_module(module)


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
