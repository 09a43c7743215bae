"""What loading makes: a checked, fully resolved tree, ready to build, show or export."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.errors import Location
from shokunin.runtime.script import Script


@dataclass
class SubtreeUse:
    """How a SubTree node was written, kept for ``show`` and the BT.CPP XML export."""

    id: str
    source: Path  # the file that defines the subtree: with ``id``, what identifies it
    file: str | None
    remaps: dict[str, Any]
    autoremap: bool
    seeds: dict[str, Any] = field(default_factory=dict)  # absolute key -> literal from a remap


@dataclass
class NodeSpec:
    """One resolved node: its registered class, path, bound ports and children."""

    type: str
    cls: type
    name: str
    path: str
    loc: Location
    ports: dict[str, Binding]
    children: list[NodeSpec]
    subtree: SubtreeUse | None = None
    conditions: dict[str, Script] = field(default_factory=dict)  # _failureIf, _onSuccess … (node.CONDITIONS)

    def walk(self):
        yield self
        for child in self.children:
            yield from child.walk()


@dataclass
class TreeSpec:
    """A loaded tree: ready to build, show or export."""

    id: str
    description: str
    file: Path
    params: dict[str, Any]
    root: NodeSpec
    result: tuple[str, ...] = ()  # root blackboard entries the run's ``result`` event carries
