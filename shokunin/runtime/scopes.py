"""Where a node of a tree being loaded is resolved, and the blackboard scope its names are in.

BT.CPP gives every SubTree instance a blackboard of its own, whose entries reach the parent's
only through remaps (or ``_autoremap``). Remapping never changes while a tree runs, so the loader
resolves it once: a :class:`Scope` per SubTree instance turns each ``{key}`` into an absolute
blackboard key, and the running tree reads one dictionary.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from shokunin.runtime.document import Item
from shokunin.runtime.errors import Location

if TYPE_CHECKING:
    from shokunin.runtime.tree_files import Source

_NAME = r"[A-Za-z_][\w\-]*"
REF = re.compile(rf"\{{(=|@?{_NAME})((?:\.{_NAME})*)\}}")  # {key}, {@key}, {=}, {key.field}
KEY_NAME = re.compile(rf"@?{_NAME}")


class Scope:
    """The blackboard scope of the root tree or of one SubTree instance."""

    def __init__(self, prefix: str, remaps: dict[str, str], parent: Scope | None, autoremap: bool):
        self.prefix = prefix
        self.remaps = remaps
        self.parent = parent
        self.autoremap = autoremap
        self.used: set[str] = set()
        self.locals: set[str] = set()  # names a literal remap seeded: always this scope's own

    def resolve(self, name: str) -> str:
        if name.startswith("@"):
            return name[1:]  # BT.CPP v4: an entry of the root blackboard
        self.used.add(name)
        if name in self.remaps:
            return self.remaps[name]
        if self.autoremap and self.parent is not None and name not in self.locals and not name.startswith("_"):
            return self.parent.resolve(name)  # BT.CPP v4: _autoremap keeps _private entries private
        return self.prefix + name


@dataclass(frozen=True, slots=True)
class Where:
    """Where a node is resolved: the same for all the children of one node."""

    scope: Scope  # the blackboard scope its {key}s resolve in
    source: Source  # the file it is written in: its ${params}, its relative paths, the subtree ids it sees
    stack: tuple[tuple[Path, str], ...]  # the (file, id) of the tree and each subtree it is inside
    depth: int  # how deep in the expanded tree

    def below(self) -> Where:
        """Where this node's children are resolved."""
        return Where(self.scope, self.source, self.stack, self.depth + 1)


@dataclass(slots=True)
class Written:
    """A node as its file writes it, its type found and its path given; read, never changed (not
    frozen: one is made for every node, and a frozen one takes six times as long to make)."""

    type: str
    cls: type
    name: str
    path: str
    loc: Location  # where its type is written
    item: Item  # its options' mapping, for where each key is written
    options: dict[str, Item]  # its options by name
    head: str  # what a message about it begins with: nothing when its path names its type already
