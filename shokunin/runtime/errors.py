"""Errors that carry where they happened.

A tree file is written by a person, so every load problem names the file, line and column, the
node path and what was expected. The loader collects problems instead of stopping at the first
one, then raises a single :class:`LoadError` holding all of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


class Location(NamedTuple):
    """A place in a tree file; line and column count from 1. A named tuple: a large tree makes
    one for every value, four times faster than a frozen dataclass."""

    file: str
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}" if self.line else self.file


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a tree: where, in which node, and what."""

    location: Location
    node_path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.node_path}: " if self.node_path else ""
        return f"{self.location}: {where}{self.message}"


class ShokuninError(Exception):
    """Base of every error shokunin raises on purpose."""


class LoadError(ShokuninError):
    """A tree (or a fault file) could not be loaded; holds every problem found."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))

    @classmethod
    def single(cls, where: str, message: str) -> LoadError:
        """A LoadError of one problem about something that is not in a file (a CLI argument)."""
        return cls([Problem(Location(where), "", message)])


class PortError(ShokuninError):
    """A port could not be read or written at run time (missing entry, wrong type)."""


class DeviceFault(ShokuninError):
    """A device is lost, cannot be trusted (it does not answer, its state stopped) or is held by
    another client (its lease, docs/bus.md): not a task's FAILURE for a Fallback or a Retry to
    try around. Raised in a node, it ends the run (FAULT, exit 3) and the tree is halted."""

    def __init__(self, device: str, message: str):
        self.device = device
        super().__init__(f"{device}: {message}")
