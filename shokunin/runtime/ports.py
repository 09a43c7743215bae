"""Port declarations and the conversion of literal port values.

A node declares its ports statically, next to its code (as BehaviorTree.CPP's ``providedPorts``),
so the catalogue is data: ``shokunin nodes --json`` prints it and the BT.CPP XML export writes it
as a ``TreeNodesModel``. A port is set in a tree either to a literal, converted and type-checked
when the tree loads, or to a ``{key}`` blackboard entry, read or written while the tree runs.
"""

from __future__ import annotations

import functools
import importlib
import math
import pathlib
from dataclasses import dataclass
from typing import Any

import yaml


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""Marks a port that has no default and must be set in the tree."""


@dataclass(frozen=True)
class Port:
    """One declared port of a node.

    ``direction`` is ``in``, ``out`` or ``inout``. ``type`` is a class, or the dotted name of a class
    in a heavy library (``"pinocchio.SE3"``), imported only when a value is first checked, so that
    the catalogue and the loader do not import it. ``bare_key`` ports name a blackboard entry even
    when written without braces (``SetBlackboard output_key: x``), as BehaviorTree.CPP allows.
    Path-typed inputs are resolved against the tree file's folder, then the package, at load.
    """

    name: str
    direction: str
    type: Any
    default: Any = REQUIRED
    doc: str = ""
    bare_key: bool = False

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def reads(self) -> bool:
        return self.direction in ("in", "inout")

    @property
    def writes(self) -> bool:
        return self.direction in ("out", "inout")

    def describe(self) -> dict[str, Any]:
        """The port as catalogue data."""
        return {
            "name": self.name,
            "direction": self.direction,
            "type": type_name(self.type),
            "default": None if self.required else _jsonable(self.default),
            "required": self.required,
            "doc": self.doc,
        }


def In(name: str, type: Any, default: Any = REQUIRED, doc: str = "", bare_key: bool = False) -> Port:  # noqa: N802
    """An input port."""
    return Port(name, "in", type, default, doc, bare_key)


def Out(name: str, type: Any, doc: str = "", bare_key: bool = False) -> Port:  # noqa: N802
    """An output port; left unset, the value is not stored anywhere."""
    return Port(name, "out", type, None, doc, bare_key)


def InOut(name: str, type: Any, default: Any = REQUIRED, doc: str = "", bare_key: bool = False) -> Port:  # noqa: N802
    """A port that is read and written (a counter, a cursor along a stroke)."""
    return Port(name, "inout", type, default, doc, bare_key)


def type_name(t: Any) -> str:
    if isinstance(t, str):
        return t.rpartition(".")[2]
    if t is object:
        return "any"
    if t is pathlib.Path:
        return "path"
    return getattr(t, "__name__", str(t))


def _jsonable(value: Any) -> Any:
    return str(value) if isinstance(value, pathlib.Path) else value


INT64 = range(-(2**63), 2**63)  # BT.CPP's ports hold 64-bit integers


def unbounded(value: Any) -> str | None:
    """What in a literal no port takes, however deep in lists and mappings: a number that is not
    finite or an integer beyond 64 bits (a count, a duration or a force that never ends, or that
    a driver cannot hold); None when there is none."""
    stack, seen = [value], set()
    while stack:
        item = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            return f"{item} is not a finite number"
        if isinstance(item, int) and not isinstance(item, bool) and item not in INT64:
            return f"{item} is beyond a 64-bit integer"
        if isinstance(item, (list, tuple, dict)) and id(item) not in seen:
            seen.add(id(item))  # a structure shared by YAML aliases is looked at once
            stack.extend([*item, *item.values()] if isinstance(item, dict) else item)
    return None


def convert(value: Any, t: Any) -> Any:
    """Convert a typed literal (from YAML) to port type ``t``; raises ValueError saying why.
    Numbers must be finite and integers fit 64 bits, for every port type (see :func:`unbounded`)."""
    problem = unbounded(value)
    if problem is not None:
        raise ValueError(problem)
    if t is object:
        return value
    if t is bool:
        if isinstance(value, bool):
            return value
    elif t is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif t is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif t is str or t is pathlib.Path:
        if isinstance(value, str):
            return value
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return str(value)
    elif isinstance(t, type) and isinstance(value, t):
        return value
    raise ValueError(f"expected {type_name(t)}, got {type(value).__name__} {value!r}")


_TRUE = {"true": True, "1": True, "false": False, "0": False}


def convert_text(text: str, t: Any) -> Any:
    """Convert a textual literal (a BT.CPP XML attribute) to port type ``t``."""
    if t is str or t is pathlib.Path:
        return text
    if t is bool:
        if text.strip().lower() in _TRUE:
            return _TRUE[text.strip().lower()]
        raise ValueError(f"expected bool (true/false), got {text!r}")
    if t is int or t is float:
        try:
            number = t(text.strip())
        except ValueError:
            raise ValueError(f"expected {'int' if t is int else 'a number'}, got {text!r}") from None
        return convert(number, t)
    try:
        parsed = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except (yaml.YAMLError, RecursionError):
        parsed = text
    if t is list and not isinstance(parsed, list) and ";" in text:
        parsed = [convert_text(part, object) for part in text.split(";")]  # BT.CPP's "1;2;3"
    return convert(parsed, t)


def accepts(value: Any, t: Any) -> bool:
    """Whether a value read from the blackboard may be handed to a port of type ``t``."""
    if t is object:
        return True
    if t is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if t is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, named_type(t) if isinstance(t, str) else t)


@functools.cache
def named_type(name: str) -> type:
    """The class a dotted port type names, imported now."""
    module, _, attribute = name.rpartition(".")
    return getattr(importlib.import_module(module), attribute)
