"""Tree files as located values.

The loader never works on bare Python values: every mapping, list and scalar of a tree file is
an :class:`Item` that remembers where it was written, so a problem found three stages later can
still point at its line and column. YAML files and BehaviorTree.CPP XML files both read into
Items; XML attributes are marked ``textual`` because they are strings to be parsed into the
port's type, where YAML scalars already have one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from shokunin.runtime.errors import LoadError, Location, Problem

MAX_DEPTH = 200  # deeper nesting than any real tree; guards the recursive stages after this one
MAX_ITEMS = 200_000  # values after alias expansion beyond twice the file's own: a "billion laughs" stops here
MAX_BYTES = 10_000_000  # a tree file or value larger than this is refused unread
_PLAIN_TAGS = ("tag:yaml.org,2002:seq", "tag:yaml.org,2002:map")
_STR_TAG = "tag:yaml.org,2002:str"
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when the wheel has it: 10x faster


@dataclass
class Item:
    """A value read from a tree file: ``dict[str, Item]``, ``list[Item]`` or a scalar."""

    value: Any
    loc: Location
    textual: bool = False
    key_locs: dict[Any, Location] | None = None  # for a mapping: where each key was written

    def key_loc(self, key: Any) -> Location:
        """Where a key of this mapping was written (the mapping's place if unknown)."""
        return (self.key_locs or {}).get(key, self.loc)

    def plain(self) -> Any:
        """The value with every Item unwrapped, as a literal port value."""
        if isinstance(self.value, dict):
            return {k: v.plain() for k, v in self.value.items()}
        if isinstance(self.value, list):
            return [v.plain() for v in self.value]
        return self.value


def wrap(value: Any, loc: Location) -> Item:
    """Plain Python data (a ``--set`` value) as Items, all at one place."""
    if isinstance(value, dict):
        return Item({k: wrap(v, loc) for k, v in value.items()}, loc)
    if isinstance(value, list):
        return Item([wrap(v, loc) for v in value], loc)
    return Item(value, loc)


def _location(file: str, mark: Any) -> Location:
    return Location(file, mark.line + 1, mark.column + 1) if mark is not None else Location(file)


def read_yaml(text: str, file: str) -> Item:
    """Parse one YAML document into Items; duplicate keys, recursive aliases, tags that are not
    YAML's own and text over MAX_BYTES are errors."""
    if len(text) > MAX_BYTES:
        raise LoadError([Problem(Location(file), "", f"{len(text)} characters, over the limit of {MAX_BYTES}")])
    try:
        root = yaml.compose(text, Loader=_YAML_LOADER)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise LoadError([Problem(_location(file, mark), "", f"YAML syntax: {exc.problem or exc}")]) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - text.rfind("\n", 0, exc.position)
        code = exc.character if isinstance(exc.character, int) else ord(exc.character[:1] or "\0")
        raise LoadError(
            [Problem(Location(file, line, col), "", f"YAML: character #x{code:04x} is not allowed")]
        ) from None
    except (yaml.YAMLError, RecursionError, UnicodeError) as exc:
        raise LoadError([Problem(Location(file, 1, 1), "", f"YAML: {exc or 'nesting too deep'}")]) from None
    if root is None:
        raise LoadError([Problem(Location(file, 1, 1), "", "empty file (expected a mapping with 'tree' and 'root')")])
    problems: list[Problem] = []
    item = _YamlConverter(file, problems).convert(root, frozenset(), 0)
    if problems:
        raise LoadError(problems)
    return item


class _YamlConverter:
    """Turns a composed YAML node graph into Items, collecting problems as it goes."""

    def __init__(self, file: str, problems: list[Problem]):
        self.file = file
        self.problems = problems
        self.constructor = yaml.constructor.SafeConstructor()
        self.count = 0  # values made, an alias's as often as it is used
        self.nodes: set[int] = set()  # the document's own nodes
        self.expanded = False  # aliases made too many values: the rest is not converted

    def error(self, node: Any, message: str) -> Item:
        loc = _location(self.file, node.start_mark)
        self.problems.append(Problem(loc, "", message))
        return Item(None, loc)

    def convert(self, node: Any, open_nodes: frozenset[int], depth: int) -> Item:
        loc = _location(self.file, node.start_mark)
        if id(node) in open_nodes:
            return self.error(node, "recursive YAML alias (a value that contains itself)")
        if depth > MAX_DEPTH:
            return self.error(node, f"nesting deeper than {MAX_DEPTH} levels")
        self.count += 1
        self.nodes.add(id(node))
        if self.expanded:
            return Item(None, loc)
        if self.count > MAX_ITEMS and self.count > 2 * len(self.nodes):
            self.expanded = True
            self.error(node, f"aliases expand the document to more than {MAX_ITEMS} values")
            return Item(None, loc)
        if isinstance(node, yaml.ScalarNode):
            if node.tag == _STR_TAG:  # most scalars of a tree: the text is the value, as PyYAML would make it
                return Item(node.value, loc)
            try:
                return Item(self.constructor.construct_object(node, deep=True), loc)
            except (yaml.YAMLError, ValueError, TypeError, OverflowError) as exc:
                return self.error(node, f"bad scalar {node.value!r}: {exc}")
        if node.tag not in _PLAIN_TAGS:  # a tag PyYAML's safe loader would drop on a list or a mapping
            return self.error(node, f"YAML tag {node.tag!r} is not allowed in a tree file")
        inner = open_nodes | {id(node)}
        if isinstance(node, yaml.SequenceNode):
            return Item([self.convert(child, inner, depth + 1) for child in node.value], loc)
        own_pairs = sum(1 for key, _ in node.value if key.tag != "tag:yaml.org,2002:merge")
        try:
            self.constructor.flatten_mapping(node)  # applies YAML merge keys (<<): merged pairs come first
        except (yaml.YAMLError, RecursionError) as exc:
            return self.error(node, f"bad merge key: {exc}")
        merged_pairs = len(node.value) - own_pairs
        mapping: dict[Any, Item] = {}
        key_locs: dict[Any, Location] = {}
        merged: set[Any] = set()
        for index, (key_node, value_node) in enumerate(node.value):
            if self.expanded:
                break
            if not isinstance(key_node, yaml.ScalarNode):
                self.error(key_node, "a mapping key must be a plain scalar")
                continue
            key = self.convert(key_node, inner, depth + 1).value
            try:
                hash(key)
            except TypeError:
                self.error(key_node, "a mapping key must be a plain scalar")
                continue
            if key in mapping and key not in merged:
                self.error(key_node, f"duplicate key {key!r}")
                continue
            if index < merged_pairs:
                if key in mapping:
                    continue  # of two merged mappings, the first wins
                merged.add(key)
            else:
                merged.discard(key)  # an explicit key overrides a merged one
            mapping[key] = self.convert(value_node, inner, depth + 1)
            key_locs[key] = _location(self.file, key_node.start_mark)
        return Item(mapping, loc, key_locs=key_locs)
