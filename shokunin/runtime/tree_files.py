"""Reading tree files: YAML or BehaviorTree.CPP v4 XML, into located values with a checked top level.

A load reads each file once, however many subtrees use it, and never more than ``MAX_BYTES``
of it. The files that ``include`` and the subtrees' ``file`` name are read too, but only from
inside the main tree's folder, the package's trees and the ``--subtrees`` roots: a tree cannot
make the loader read, and quote, any other file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from shokunin.runtime.btcpp_xml import read_xml
from shokunin.runtime.document import MAX_BYTES, Item, read_yaml
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.params import Params
from shokunin.runtime.problems import Problems, suggest
from shokunin.runtime.scopes import KEY_NAME

PACKAGE_DIR = Path(__file__).resolve().parent.parent  # the shokunin package: trees/, scenes/, data/
BUILTIN_TREES = PACKAGE_DIR / "trees"
TOP_LEVEL_KEYS = ("tree", "description", "params", "result", "include", "subtrees", "root")


@dataclass
class Source:
    """One parsed tree file."""

    file: Path
    display: str
    id: str
    description: str
    params: dict[str, Item]
    subtrees: dict[str, Item]
    root: Item | None
    result: tuple[str, ...] = ()
    parent: Source | None = None  # the file that included this one, for subtree id lookup
    includes: list[Source] = field(default_factory=list)  # the files ``include`` names: their trees are ids here


def read_yaml_file(path: Path, what: str) -> Item:
    """A YAML file that is not a tree (``what``: "fault file", "bus security file") as Items;
    LoadError naming it when it cannot be read."""
    display = display_path(path)
    try:
        return read_yaml(path.read_text(encoding="utf-8"), display)
    except (OSError, UnicodeDecodeError) as exc:
        raise LoadError([Problem(Location(display), "", f"cannot read {what}: {exc}")]) from None


def display_path(path: Path) -> str:
    """A file name for messages: relative to the working folder when inside it."""
    try:
        relative = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if relative.startswith("..") else relative


def resolve_tree(tree: str | Path) -> Path:
    """A tree argument (a path, or the name of a built-in tree) as a file path."""
    path = Path(tree)
    if is_file(path):
        return path.resolve()
    for suffix in (".yaml", ".yml", ".xml"):
        candidate = BUILTIN_TREES / f"{tree}{suffix}"
        if is_file(candidate):
            return candidate
    known = sorted(p.stem for p in BUILTIN_TREES.glob("*.yaml")) if BUILTIN_TREES.is_dir() else []
    raise LoadError(
        [
            Problem(
                Location(str(tree)),
                "",
                f"no such tree file, nor a built-in tree (built-in: {', '.join(known) or 'none'})",
            )
        ]
    )


def is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name with a NUL byte, or too long
        return False


def chain(source: Source | None) -> Iterator[Source]:
    """``source`` and the files that included or used it, up to the main tree's."""
    while source is not None:
        yield source
        source = source.parent


def visible(source: Source) -> Iterator[Source]:
    """The sources whose trees a subtree id may name from ``source``: it, the files that
    included or used it, and every file any of them includes."""
    seen: set[Path] = set()
    pending = list(chain(source))
    while pending:
        owner = pending.pop(0)
        if owner.file not in seen:
            seen.add(owner.file)
            yield owner
            pending.extend(owner.includes)


class TreeFiles:
    """The tree files of one load, each read once; reading one declares its parameters."""

    def __init__(self, problems: Problems, params: Params, subtree_roots: list[Path]):
        self.problems = problems
        self.params = params
        self.subtree_roots = subtree_roots
        self.sources: dict[Path, Source | None] = {}

    def read(self, file: Path, used_at: Location, parent: Source | None, included: bool = False) -> Source | None:
        """A tree file, read once; ``included`` (by ``include``) it needs no root of its own."""
        file = file.resolve()
        if file in self.sources:
            return self.sources[file]
        self.sources[file] = None  # a file that includes itself finds None while it is read
        display = display_path(file)
        try:
            with file.open("rb") as stream:
                data = stream.read(MAX_BYTES + 1)  # never more: a huge file (or /dev/zero) is refused unread
            if len(data) > MAX_BYTES:
                self.problems.add(used_at, "", f"tree file {display} is larger than {MAX_BYTES // 1_000_000} MB")
                return None
            text = data.decode("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            self.problems.add(used_at, "", f"cannot read tree file {display}: {exc}")
            return None
        try:
            if file.suffix == ".xml" or text.lstrip().startswith("<"):
                doc = read_xml(text, display, needs_main=not included)
            else:
                doc = read_yaml(text, display)
        except LoadError as exc:
            self.problems.found.extend(exc.problems)
            return None
        source = self._top_level(doc, file, display, parent, included)
        self.sources[file] = source
        if source is not None:
            self._include(doc.value.get("include"), source)
            self.params.declare(source.params, file.parent, display)
        return source

    def find(self, text: str, loc: Location, source: Source, path: str) -> Path | None:
        """A tree file another names (a subtree's ``file``, an include): next to the naming file
        or among the built-in trees, and inside the main tree's folder or a subtree root."""
        try:
            tried = [(source.file.parent / text).resolve(), (BUILTIN_TREES / text).resolve()]
        except (OSError, ValueError, RuntimeError) as exc:
            self.problems.add(loc, path, f"not a usable subtree file name: {text!r} ({exc})")
            return None
        file = next((t for t in tried if is_file(t)), None)
        if file is None:
            self.problems.add(
                loc, path, f"subtree file not found: {text} (looked in {', '.join(display_path(t) for t in tried)})"
            )
            return None
        *_, top = chain(source)
        roots = [top.file.parent, BUILTIN_TREES, *self.subtree_roots]
        if not any(file.is_relative_to(root) for root in roots):
            self.problems.add(
                loc, path, f"subtree file {text} is outside the tree's folder and the subtree roots (--subtrees DIR)"
            )
            return None
        return file

    def _include(self, listed: Item | None, source: Source) -> None:
        """The files ``include`` names (YAML) or ``<include path>`` (XML), read as sources whose
        trees this file may use by id."""
        if listed is None:
            return
        if not isinstance(listed.value, list):
            self.problems.add(listed.loc, "", "'include' must be a list of tree files")
            return
        for item in listed.value:
            if not isinstance(item.value, str) or not item.value:
                self.problems.add(item.loc, "", f"an include is a tree file's path, got {item.plain()!r}")
                continue
            file = self.find(item.value, item.loc, source, "")
            included = None if file is None else self.read(file, item.loc, source, included=True)
            if included is not None:
                source.includes.append(included)

    def _top_level(
        self, doc: Item, file: Path, display: str, parent: Source | None, included: bool = False
    ) -> Source | None:
        problem = self.problems.add
        if not isinstance(doc.value, dict):
            problem(doc.loc, "", "a tree file is a mapping with 'tree' and 'root'")
            return None
        top = doc.value
        for key, item in top.items():
            if key not in TOP_LEVEL_KEYS:
                problem(item.loc, "", f"unknown top-level key {key!r}{suggest(str(key), list(TOP_LEVEL_KEYS))}")
        tree_id = top.get("tree")
        if tree_id is None or not isinstance(tree_id.value, str) or not tree_id.value:
            problem(tree_id.loc if tree_id else doc.loc, "", "'tree' (the tree's id, a string) is required")
        description = top.get("description")
        if description is not None and not isinstance(description.value, str):
            problem(description.loc, "", "'description' must be a string")
        mappings = {}
        for key in ("params", "subtrees"):
            item = top.get(key)
            if item is not None and item.value is not None and not isinstance(item.value, dict):
                problem(item.loc, "", f"'{key}' must be a mapping")
                item = None
            mappings[key] = {str(k): v for k, v in item.value.items()} if item is not None and item.value else {}
        if "root" not in top and not included:
            problem(doc.loc, "", "'root' (the tree's top node) is required")
        result = top.get("result")
        result_keys: list[str] = []
        if result is not None:
            names = result.value if isinstance(result.value, list) else None
            if names is None or not all(isinstance(n.value, str) and KEY_NAME.fullmatch(n.value) for n in names):
                problem(result.loc, "", "'result' must be a list of blackboard entry names")
            else:
                result_keys = [n.value.removeprefix("@") for n in names]
        return Source(
            file=file,
            display=display,
            id=tree_id.value if tree_id is not None and isinstance(tree_id.value, str) else file.stem,
            description=description.value if description is not None and isinstance(description.value, str) else "",
            params=mappings["params"],
            subtrees=mappings["subtrees"],
            root=top.get("root"),
            result=tuple(result_keys),
            parent=parent,
        )
