"""The blackboard of one running tree.

BehaviorTree.CPP gives each SubTree its own blackboard and remaps chosen entries to the parent's.
That wiring never changes while a tree runs, so shokunin resolves it when the tree loads: every
port ends up bound to an absolute key (``grasp`` at the root, ``draw-all/pick_pen/grasp`` for an
entry private to a subtree instance) and a read at run time is one dictionary lookup. Dotted
references (``{scene.surface}``) read a field of the entry: a mapping key or an attribute.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from shokunin.runtime.errors import PortError


@dataclass(frozen=True)
class Binding:
    """What one port of one node is set to: a literal, or an absolute key plus fields."""

    literal: Any = None
    key: str | None = None
    fields: tuple[str, ...] = ()
    written: Any = None  # the value as written in the tree (or the default remap), for show and export
    given: bool = False  # whether the tree sets the port (else it holds the port's default)


class Entries(dict):
    """The entries of a blackboard, counting each one's writes (BT.CPP's sequence ids, which
    WasEntryUpdated, SkipUnlessUpdated and WaitValueUpdate compare); reads are a dict's."""

    __slots__ = ("versions",)

    def __init__(self) -> None:
        super().__init__()
        self.versions: dict[str, int] = {}

    def __setitem__(self, key: str, value: Any) -> None:
        dict.__setitem__(self, key, value)
        self.versions[key] = self.versions.get(key, 0) + 1


class Blackboard:
    """Entries of one tree, keyed by absolute name."""

    def __init__(self) -> None:
        self.entries = Entries()

    def read(self, key: str, fields: tuple[str, ...] = ()) -> Any:
        try:
            value = self.entries[key]
        except KeyError:
            raise PortError(f"blackboard entry '{key}' is not set") from None
        for field in fields:
            if isinstance(value, Mapping):
                if field not in value:
                    raise PortError(f"blackboard entry '{key}' has no field '{field}'")
                value = value[field]
            elif hasattr(value, field):
                value = getattr(value, field)
            else:
                raise PortError(f"blackboard entry '{key}' ({type(value).__name__}) has no field '{field}'")
        return value

    def has(self, key: str) -> bool:
        return key in self.entries

    def write(self, key: str, value: Any) -> None:
        self.entries[key] = value

    def remove(self, key: str) -> None:
        self.entries.pop(key, None)

    def version(self, key: str) -> int:
        """How many times ``key`` has been written (0: never, or removed and not written since)."""
        return self.entries.versions.get(key, 0) if key in self.entries else 0
