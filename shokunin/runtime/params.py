"""A tree's parameters, and ``${name}`` substituted on the values that name them.

A tree declares parameters with defaults (``params:``); ``--set`` overrides them, and an
included or subtree file may declare more. A value that is exactly ``${name}`` becomes the
parameter's value itself (a list stays a list); a longer string gets its text; ``$$`` is a
literal ``$``. A parameter's relative path resolves against the folder of the file that set it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shokunin.runtime.document import Item, wrap
from shokunin.runtime.errors import Location
from shokunin.runtime.problems import Problems, suggest

_PARAM = re.compile(r"\$\$|\$\{([^}]*)\}")


@dataclass
class Param:
    item: Item
    base: Path  # relative paths in the value resolve against this folder
    origin: str


def _names(text: str) -> list[str]:
    """The parameters ``${name}`` in ``text`` names."""
    return [match.group(1) for match in _PARAM.finditer(text) if match.group(1) is not None]


class Params:
    """The parameters of one load: those its files declare, and the ``--set`` overrides."""

    def __init__(self, problems: Problems, overrides: dict[str, Any]):
        self.problems = problems
        self.declared: dict[str, Param] = {}
        self.resolved: set[str] = set()  # parameters whose defaults were substituted
        self.overrides = {
            name: Param(wrap(value, Location(f"--set {name}")), Path.cwd(), "--set")
            for name, value in overrides.items()
        }

    def declare(self, params: dict[str, Item], base: Path, origin: str) -> None:
        """A file's ``params``: those not declared yet, their defaults substituted."""
        for name, item in params.items():
            self.declared.setdefault(name, Param(item, base, origin))
        for name in params:
            self._resolve_default(name)

    def value(self, name: str) -> Param:
        return self.overrides[name] if name in self.overrides else self.declared[name]

    def values(self) -> dict[str, Any]:
        """Every declared parameter's value, as plain data."""
        return {name: self.value(name).item.plain() for name in self.declared}

    def check_overrides(self) -> None:
        """A ``--set`` of a parameter no file declares is a problem."""
        for name, param in self.overrides.items():
            if name not in self.declared:
                self.problems.add(param.item.loc, "", self._unknown(name))

    def _unknown(self, name: str) -> str:
        return f"unknown parameter '{name}'{suggest(name, sorted(self.declared))}"

    def _resolve_default(self, name: str, naming: tuple[str, ...] = ()) -> None:
        """A parameter's default may name other parameters (``scene: plate_${mode}``): substituted
        once, from their values as set (``--set`` included), those it names first; a cycle is an
        error."""
        if name in self.resolved or name in self.overrides:
            return
        param = self.declared[name]
        if name in naming:
            cycle = " -> ".join((*naming[naming.index(name) :], name))
            self.problems.add(param.item.loc, f"params.{name}", f"parameters name each other in a cycle: {cycle}")
            self.resolved.update(naming)
            return
        if isinstance(param.item.value, str) and "$" in param.item.value:
            for other in _names(param.item.value):
                if other in self.declared:
                    self._resolve_default(other, (*naming, name))
            if name in self.resolved:  # a cycle through it was reported
                return
            item, _ = self.substitute(param.item, param.base, f"params.{name}")
            if item is not None:
                self.declared[name] = Param(item, param.base, param.origin)
        self.resolved.add(name)

    def substitute(self, item: Item, base: Path, path: str) -> tuple[Item | None, Path]:
        """``${name}`` in a string: the parameter's value itself if the string is exactly that,
        else its text interpolated; ``$$`` is a literal ``$``. Returns the item (None after a
        reported problem) and the folder its relative paths resolve against."""
        if not isinstance(item.value, str) or "$" not in item.value:
            return item, base
        text = item.value
        whole = _PARAM.fullmatch(text)
        if whole and whole.group(1) is not None:
            name = whole.group(1)
            if name not in self.declared:
                self.problems.add(item.loc, path, self._unknown(name))
                return None, base
            param = self.value(name)
            return Item(param.item.value, item.loc, param.item.textual or item.textual, param.item.key_locs), param.base
        failed = False

        def replace(match: re.Match) -> str:
            nonlocal failed
            name = match.group(1)
            if name is None:
                return "$"
            if name not in self.declared:
                self.problems.add(item.loc, path, self._unknown(name))
            elif isinstance(self.value(name).item.value, (dict, list)):
                self.problems.add(
                    item.loc, path, f"parameter '{name}' is a list or mapping: use it as a whole value, \"${{{name}}}\""
                )
            else:
                value = self.value(name).item.value
                return "" if value is None else str(value)
            failed = True
            return ""

        text = _PARAM.sub(replace, text)
        return (None if failed else Item(text, item.loc, item.textual)), base
