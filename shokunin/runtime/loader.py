"""Loading a tree: tree files in, one checked and fully resolved :class:`TreeSpec` out.

Stages, each on located values (:mod:`shokunin.runtime.document`) so every problem has a place:

1. read the file (YAML, or BehaviorTree.CPP v4 XML) and check its top level;
2. substitute ``${param}`` (tree defaults, ``--set`` overrides, parameters of included files);
3. resolve each node: its type from the registry, its options against the class's declared
   ports, literals converted to the port types, ``{key}`` references bound to absolute
   blackboard keys through the SubTree scopes (BT.CPP's remapping, done once, statically);
4. expand subtrees (by ``id`` or ``file``), refusing a subtree that includes itself.

Problems are collected, not raised one by one: a :class:`LoadError` carries all of them, and it
is the only exception loading raises on any input.
"""

from __future__ import annotations

import contextlib
import difflib
import gc
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shokunin.runtime import registry
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.btcpp_xml import read_xml
from shokunin.runtime.document import MAX_BYTES, MAX_DEPTH, Item, read_yaml, wrap
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.node import CONDITIONS
from shokunin.runtime.ports import Port, convert, convert_text, type_name
from shokunin.runtime.script import Script, ScriptSyntaxError, compile_script

PACKAGE_DIR = Path(__file__).resolve().parent.parent  # the shokunin package: trees/, scenes/, data/
BUILTIN_TREES = PACKAGE_DIR / "trees"
MAX_NODES = 100_000  # a subtree used inside subtrees can multiply; beyond this it is a mistake
TOP_LEVEL_KEYS = ("tree", "description", "params", "result", "include", "subtrees", "root")
STRUCTURE_KEYS = ("name", "children", "child")

_PARAM = re.compile(r"\$\$|\$\{([^}]*)\}")
_NAME = r"[A-Za-z_][\w\-]*"
_REF = re.compile(rf"\{{(=|@?{_NAME})((?:\.{_NAME})*)\}}")
_KEY_NAME = re.compile(rf"@?{_NAME}")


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


@dataclass
class _Source:
    """One parsed tree file."""

    file: Path
    display: str
    id: str
    description: str
    params: dict[str, Item]
    subtrees: dict[str, Item]
    root: Item | None
    result: tuple[str, ...] = ()
    parent: _Source | None = None  # the file that included this one, for subtree id lookup
    includes: list[_Source] = field(default_factory=list)  # the files ``include`` names: their trees are ids here


@dataclass
class _Param:
    item: Item
    base: Path  # relative paths in the value resolve against this folder
    origin: str


class _Siblings:
    """The names taken among one node's children: a second ``name`` becomes ``name#2``."""

    def __init__(self) -> None:
        self.taken: set[str] = set()
        self.next: dict[str, int] = {}  # the number to try next for a name (so n siblings cost n, not n²)

    def claim(self, name: str) -> str:
        count = self.next.get(name, 1)
        unique = name if count == 1 else f"{name}#{count}"
        while unique in self.taken:
            count += 1
            unique = f"{name}#{count}"
        self.taken.add(unique)
        self.next[name] = count + 1
        return unique


class _Scope:
    """The blackboard scope of the root tree or of one SubTree instance."""

    def __init__(self, prefix: str, remaps: dict[str, str], parent: _Scope | None, autoremap: bool):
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
    if _is_file(path):
        return path.resolve()
    for suffix in (".yaml", ".yml", ".xml"):
        candidate = BUILTIN_TREES / f"{tree}{suffix}"
        if _is_file(candidate):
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


def load_tree(
    tree: str | Path, overrides: dict[str, Any] | None = None, subtree_roots: tuple[str | Path, ...] = ()
) -> TreeSpec:
    """Load, resolve and check a tree; raises LoadError listing every problem found.

    Subtree files are read only from inside the tree's folder, the package's trees and
    ``subtree_roots``: a tree cannot make the loader read, and quote, any other file."""
    with _no_cycle_collection():
        return _Loader(overrides or {}, subtree_roots).load(resolve_tree(tree))


@contextlib.contextmanager
def _no_cycle_collection():
    """Pause Python's cycle collector: loading makes a located value for every scalar of the
    file, none of them in a cycle, and the collector's passes over them were 60 % of a large
    tree's loading time (1 MB: 1.19 s with them, 0.47 s without)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name with a NUL byte, or too long
        return False


def _names(text: str) -> list[str]:
    """The parameters ``${name}`` in ``text`` names."""
    return [match.group(1) for match in _PARAM.finditer(text) if match.group(1) is not None]


def _suggest(word: str, options: list[str]) -> str:
    close = difflib.get_close_matches(word, options, n=1)
    if close:
        return f" (expected {close[0]})"
    return f" (expected one of: {', '.join(options)})" if options else ""


class _Loader:
    def __init__(self, overrides: dict[str, Any], subtree_roots: tuple[str | Path, ...] = ()):
        self.subtree_roots = [Path(root).resolve() for root in subtree_roots]
        self.problems: list[Problem] = []
        self.sources: dict[Path, _Source | None] = {}
        self.params: dict[str, _Param] = {}
        self.resolved: set[str] = set()  # parameters whose defaults were substituted
        self.overrides = {
            name: _Param(wrap(value, Location(f"--set {name}")), Path.cwd(), "--set")
            for name, value in overrides.items()
        }
        self.node_count = 0

    # -- problems ---------------------------------------------------------------------------

    def problem(self, loc: Location, path: str, message: str) -> None:
        self.problems.append(Problem(loc, path, message))

    # -- files ------------------------------------------------------------------------------

    def load(self, file: Path) -> TreeSpec:
        source = self.read_source(file, Location(display_path(file)), None)
        root = None
        if source is not None and source.root is not None:
            for _ in range(2):  # a second pass when an included file declared parameters used before it
                known = set(self.params)
                read_problems = len(self.problems)
                self.node_count = 0
                root = self.node(
                    source.root, _Scope("", {}, None, False), "", source, [(source.file, source.id)], 0, _Siblings()
                )
                if set(self.params) == known:
                    break
                del self.problems[read_problems:]
        for name, param in self.overrides.items():
            if name not in self.params:
                self.problem(param.item.loc, "", f"unknown parameter '{name}'{_suggest(name, sorted(self.params))}")
        if self.problems or source is None or root is None:
            raise LoadError(self.problems or [Problem(Location(display_path(file)), "", "tree has no root")])
        params = {name: self.param(name).item.plain() for name in self.params}
        return TreeSpec(source.id, source.description, source.file, params, root, source.result)

    def read_source(
        self, file: Path, used_at: Location, parent: _Source | None, included: bool = False
    ) -> _Source | None:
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
                self.problem(used_at, "", f"tree file {display} is larger than {MAX_BYTES // 1_000_000} MB")
                return None
            text = data.decode("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            self.problem(used_at, "", f"cannot read tree file {display}: {exc}")
            return None
        try:
            if file.suffix == ".xml" or text.lstrip().startswith("<"):
                doc = read_xml(text, display, needs_main=not included)
            else:
                doc = read_yaml(text, display)
        except LoadError as exc:
            self.problems.extend(exc.problems)
            return None
        source = self.top_level(doc, file, display, parent, included)
        self.sources[file] = source
        if source is not None:
            self.include(doc.value.get("include"), source)
        if source is not None:
            for name, item in source.params.items():
                self.params.setdefault(name, _Param(item, file.parent, display))
            for name in source.params:
                self.resolve_default(name)
        return source

    def include(self, listed: Item | None, source: _Source) -> None:
        """The files ``include`` names (YAML) or ``<include path>`` (XML), read as sources whose
        trees this file may use by id."""
        if listed is None:
            return
        if not isinstance(listed.value, list):
            self.problem(listed.loc, "", "'include' must be a list of tree files")
            return
        for item in listed.value:
            if not isinstance(item.value, str) or not item.value:
                self.problem(item.loc, "", f"an include is a tree file's path, got {item.plain()!r}")
                continue
            file = self.tree_file(item.value, item.loc, source, "")
            included = None if file is None else self.read_source(file, item.loc, source, included=True)
            if included is not None:
                source.includes.append(included)

    def top_level(
        self, doc: Item, file: Path, display: str, parent: _Source | None, included: bool = False
    ) -> _Source | None:
        if not isinstance(doc.value, dict):
            self.problem(doc.loc, "", "a tree file is a mapping with 'tree' and 'root'")
            return None
        top = doc.value
        for key, item in top.items():
            if key not in TOP_LEVEL_KEYS:
                self.problem(item.loc, "", f"unknown top-level key {key!r}{_suggest(str(key), list(TOP_LEVEL_KEYS))}")
        tree_id = top.get("tree")
        if tree_id is None or not isinstance(tree_id.value, str) or not tree_id.value:
            self.problem(tree_id.loc if tree_id else doc.loc, "", "'tree' (the tree's id, a string) is required")
        description = top.get("description")
        if description is not None and not isinstance(description.value, str):
            self.problem(description.loc, "", "'description' must be a string")
        mappings = {}
        for key in ("params", "subtrees"):
            item = top.get(key)
            if item is not None and item.value is not None and not isinstance(item.value, dict):
                self.problem(item.loc, "", f"'{key}' must be a mapping")
                item = None
            mappings[key] = {str(k): v for k, v in item.value.items()} if item is not None and item.value else {}
        if "root" not in top and not included:
            self.problem(doc.loc, "", "'root' (the tree's top node) is required")
        result = top.get("result")
        result_keys: list[str] = []
        if result is not None:
            names = result.value if isinstance(result.value, list) else None
            if names is None or not all(isinstance(n.value, str) and _KEY_NAME.fullmatch(n.value) for n in names):
                self.problem(result.loc, "", "'result' must be a list of blackboard entry names")
            else:
                result_keys = [n.value.removeprefix("@") for n in names]
        return _Source(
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

    # -- parameters -------------------------------------------------------------------------

    def param(self, name: str) -> _Param:
        return self.overrides[name] if name in self.overrides else self.params[name]

    def resolve_default(self, name: str, naming: tuple[str, ...] = ()) -> None:
        """A parameter's default may name other parameters (``scene: plate_${mode}``): substituted
        once, from their values as set (``--set`` included), those it names first; a cycle is an
        error."""
        if name in self.resolved or name in self.overrides:
            return
        param = self.params[name]
        if name in naming:
            cycle = " -> ".join((*naming[naming.index(name) :], name))
            self.problem(param.item.loc, f"params.{name}", f"parameters name each other in a cycle: {cycle}")
            self.resolved.update(naming)
            return
        if isinstance(param.item.value, str) and "$" in param.item.value:
            for other in _names(param.item.value):
                if other in self.params:
                    self.resolve_default(other, (*naming, name))
            if name in self.resolved:  # a cycle through it was reported
                return
            item, _ = self.substitute(param.item, param.base, f"params.{name}")
            if item is not None:
                self.params[name] = _Param(item, param.base, param.origin)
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
            if name not in self.params:
                self.problem(item.loc, path, f"unknown parameter '{name}'{_suggest(name, sorted(self.params))}")
                return None, base
            param = self.param(name)
            return Item(param.item.value, item.loc, param.item.textual or item.textual, param.item.key_locs), param.base
        failed = False

        def replace(match: re.Match) -> str:
            nonlocal failed
            name = match.group(1)
            if name is None:
                return "$"
            if name not in self.params:
                self.problem(item.loc, path, f"unknown parameter '{name}'{_suggest(name, sorted(self.params))}")
            elif isinstance(self.param(name).item.value, (dict, list)):
                self.problem(
                    item.loc, path, f"parameter '{name}' is a list or mapping: use it as a whole value, \"${{{name}}}\""
                )
            else:
                value = self.param(name).item.value
                return "" if value is None else str(value)
            failed = True
            return ""

        text = _PARAM.sub(replace, text)
        return (None if failed else Item(text, item.loc, item.textual)), base

    # -- nodes ------------------------------------------------------------------------------

    def node(
        self,
        item: Item,
        scope: _Scope,
        parent_path: str,
        source: _Source,
        stack: list[tuple[Path, str]],
        depth: int,
        sibling_names: _Siblings,
    ) -> NodeSpec | None:
        where = parent_path
        if depth > MAX_DEPTH:
            self.problem(item.loc, where, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        self.node_count += 1
        if self.node_count > MAX_NODES:
            if self.node_count == MAX_NODES + 1:
                self.problem(item.loc, where, f"tree expands to more than {MAX_NODES} nodes")
            return None
        if isinstance(item.value, str):
            type_item, options = item, Item({}, item.loc)  # shorthand: a bare node type
        elif isinstance(item.value, dict) and len(item.value) == 1:
            ((type_name_, options),) = item.value.items()
            type_item = Item(type_name_, item.key_loc(type_name_))
        else:
            self.problem(item.loc, where, "a node is a one-key mapping {NodeType: {ports and options}}")
            return None
        node_type = type_item.value
        if not isinstance(node_type, str):
            self.problem(item.loc, where, f"a node type must be a name, got {node_type!r}")
            return None
        type_path = f"{parent_path}/{node_type}" if parent_path else node_type
        cls = registry.node_class(node_type)
        if cls is None:
            self.problem(
                type_item.loc, type_path, f"unknown node type '{node_type}'{_suggest(node_type, registry.node_types())}"
            )
            return None
        if options.value is None:
            options = Item({}, options.loc)
        if not isinstance(options.value, dict):
            self.problem(options.loc, type_path, f"options must be a mapping, got {options.value!r}")
            return None
        opts: dict[str, Item] = {}
        for key, value in options.value.items():
            if isinstance(key, str):
                opts[key] = value
            else:
                self.problem(options.key_loc(key), type_path, f"option names are strings, got {key!r}")

        default_name = node_type
        if node_type == "SubTree":
            default_name = _subtree_default_name(opts)
        name = self.node_name(opts.get("name"), default_name, source, where)
        unique = sibling_names.claim(name)
        path = f"{parent_path}/{unique}" if parent_path else unique

        head = "" if name == node_type else f"{node_type}: "  # the path names the type already
        if node_type == "SubTree":
            return self.subtree(cls, opts, name, path, type_item.loc, scope, source, stack, depth)
        return self.plain_node(cls, node_type, head, options, name, path, type_item.loc, scope, source, stack, depth)

    def node_name(self, item: Item | None, default: str, source: _Source, where: str) -> str:
        if item is None:
            return default
        substituted, _ = self.substitute(item, source.file.parent, where)
        if substituted is None:
            return default
        item = substituted
        if isinstance(item.value, (str, int, float)) and not isinstance(item.value, bool) and str(item.value):
            name = str(item.value)
            if "/" not in name:
                return name
        self.problem(item.loc, where, f"name must be a non-empty string without '/', got {item.plain()!r}")
        return default

    def plain_node(
        self, cls, node_type, head, options, name, path, loc, scope, source, stack, depth
    ) -> NodeSpec | None:
        opts = {key: value for key, value in options.value.items() if isinstance(key, str)}
        least, most = cls.CHILDREN
        child_items: list[Item] = []
        for key in ("children", "child"):
            if key in opts:
                wanted = None if most == 0 else "child" if most == 1 else "children"
                if key != wanted:
                    expected = f"(it takes '{wanted}')" if wanted else "(it is a leaf and takes none)"
                    self.problem(options.key_loc(key), path, f"{head}unknown option '{key}' {expected}")
                elif key == "children":
                    if not isinstance(opts[key].value, list):
                        self.problem(opts[key].loc, path, f"{head}'children' must be a list of nodes")
                    else:
                        child_items = list(opts[key].value)
                else:
                    child_items = [opts[key]]
        conditions = self.conditions(opts, head, path, scope, source)
        ports = self.bind_ports(cls, head, options, path, loc, scope, source)
        siblings = _Siblings()
        children = [self.node(c, scope, path, source, stack, depth + 1, siblings) for c in child_items]
        if len(child_items) < least or (most is not None and len(child_items) > most):
            if most == 1:
                self.problem(loc, path, f"{node_type} takes exactly one child (option 'child')")
            else:
                self.problem(loc, path, f"{node_type} needs at least {least} child (option 'children')")
        if ports is None or conditions is None or any(c is None for c in children):
            return None
        for message in cls.check_ports(ports, len(children)):
            self.problem(loc, path, f"{head}{message}")
        return NodeSpec(node_type, cls, name, path, loc, ports, children, conditions=conditions)  # type: ignore[arg-type]

    def conditions(self, opts: dict[str, Item], head: str, path: str, scope: _Scope, source: _Source):
        """A node's pre- and post-conditions (``_failureIf`` …), compiled; None if one is wrong."""
        found: dict[str, Script] = {}
        ok = True
        for key in CONDITIONS:
            if key in opts:
                substituted, _ = self.substitute(opts[key], source.file.parent, path)
                binding = (
                    None
                    if substituted is None
                    else self.script(substituted.value, substituted.loc, path, f"{head}'{key}'", scope)
                )
                if binding is None:
                    ok = False
                else:
                    found[key] = binding.literal
        return found if ok else None

    def bind_ports(self, cls, head, options, path, loc, scope, source) -> dict[str, Binding] | None:
        bindings: dict[str, Binding] = {}
        ok = True
        for key, item in options.value.items():
            if key in STRUCTURE_KEYS or key in CONDITIONS or not isinstance(key, str):
                continue
            port = cls.PORT_MAP.get(key)
            if port is None:
                ok = False
                names = [p.name for p in cls.PORTS] + ["name"]
                self.problem(options.key_loc(key), path, f"{head}unknown option '{key}'{_suggest(key, names)}")
                continue
            binding = self.bind(port, item, head, path, scope, source)
            if binding is None:
                ok = False
            bindings[key] = binding
        for port in cls.PORTS:
            if port.name in bindings:
                continue
            if port.direction == "out":
                bindings[port.name] = Binding()
            elif port.required:
                ok = False
                doc = f": {port.doc}" if port.doc else ""
                self.problem(loc, path, f"{head}missing required port '{port.name}' ({type_name(port.type)}{doc})")
            elif isinstance(port.default, str) and (ref := _REF.fullmatch(port.default)) and not ref.group(2):
                name = port.name if ref.group(1) == "=" else ref.group(1)  # BT.CPP v4: a default remapped to an entry
                bindings[port.name] = Binding(key=scope.resolve(name), written=port.default)
            else:
                bindings[port.name] = Binding(literal=port.default)
        return bindings if ok else None  # type: ignore[return-value]

    def bind(self, port: Port, item: Item, head: str, path: str, scope: _Scope, source: _Source) -> Binding | None:
        substituted, base = self.substitute(item, source.file.parent, path)
        if substituted is None:
            return None
        item = substituted
        value = item.value if isinstance(item.value, str) else item.plain()
        what = f"{head}port '{port.name}'"
        if port.type is Script:
            return self.script(value, item.loc, path, what, scope)
        if isinstance(value, str):
            ref = _REF.fullmatch(value)
            if ref is not None:
                name = port.name if ref.group(1) == "=" else ref.group(1)
                fields = tuple(ref.group(2).split(".")[1:])
                if fields and port.writes:
                    self.problem(item.loc, path, f"{what} writes, so it cannot name a field ({value})")
                    return None
                return Binding(key=scope.resolve(name), fields=fields, written=value, given=True)
            if port.bare_key:
                if _KEY_NAME.fullmatch(value):
                    return Binding(key=scope.resolve(value), written=value, given=True)
                self.problem(item.loc, path, f"{what} names a blackboard entry; {value!r} is not a valid name")
                return None
        if port.writes:
            self.problem(item.loc, path, f"{what} is an output and needs a {{key}} to write to, got {value!r}")
            return None
        if isinstance(value, str):
            value = _unescape_braces(value)
            if value is None:
                self.problem(
                    item.loc,
                    path,
                    f"{what}: a lone '{{' in {item.value!r}; write '{{{{' for a brace, or the whole value as {{key}}",
                )
                return None
        try:
            literal = (
                convert_text(value, port.type) if item.textual and isinstance(value, str) else convert(value, port.type)
            )
        except ValueError as exc:
            self.problem(item.loc, path, f"{what}: {exc}")
            return None
        if port.type is Path:
            literal = self.find_path(literal, base, port, item.loc, path, what)
            if literal is None:
                return None
        written = item.value if isinstance(item.value, str) else item.plain()
        return Binding(literal=literal, written=written, given=True)

    def script(self, code: Any, loc: Location, path: str, what: str, scope: _Scope) -> Binding | None:
        """A script port: compiled now, its entry names resolved through the scope."""
        try:
            compiled = compile_script(code if isinstance(code, str) else str(code), scope.resolve)
        except ScriptSyntaxError as exc:
            self.problem(loc, path, f"{what}: {exc} of {code!r}")
            return None
        return Binding(literal=compiled, written=code, given=True)

    def find_path(self, text: str, base: Path, port: Port, loc: Location, path: str, what: str) -> Path | None:
        try:
            candidate = Path(text).expanduser()
            tried = (
                [candidate]
                if candidate.is_absolute()
                else [(base / candidate).resolve(), (PACKAGE_DIR / candidate).resolve()]
            )
            found = next((option for option in tried if option.exists()), None)
        except (OSError, ValueError, RuntimeError) as exc:
            self.problem(loc, path, f"{what}: not a usable path: {text!r} ({exc})")
            return None
        if found is not None:
            return found
        if not port.reads:
            return tried[0]
        self.problem(
            loc, path, f"{what}: file not found: {text} (looked in {', '.join(display_path(t) for t in tried)})"
        )
        return None

    # -- subtrees ---------------------------------------------------------------------------

    def subtree(self, cls, opts, name, path, loc, scope, source, stack, depth) -> NodeSpec | None:
        reference = {key: opts[key] for key in ("id", "file") if key in opts}
        if len(reference) != 1:
            self.problem(loc, path, "SubTree needs exactly one of 'id' (a subtree of this file) or 'file'")
            return None
        ((kind, written_ref),) = reference.items()
        ref_item, _ = self.substitute(written_ref, source.file.parent, path)
        if ref_item is None:
            return None
        if not isinstance(ref_item.value, str) or not ref_item.value:
            self.problem(ref_item.loc, path, f"SubTree: '{kind}' must be a string")
            return None
        autoremap = False
        if "_autoremap" in opts:
            flag, _ = self.substitute(opts["_autoremap"], source.file.parent, path)
            try:
                if flag is not None:
                    autoremap = convert_text(flag.value, bool) if flag.textual else convert(flag.value, bool)
            except ValueError as exc:
                self.problem(flag.loc, path, f"SubTree: '_autoremap': {exc}")
        conditions = self.conditions(opts, "SubTree: ", path, scope, source)
        options = ("id", "file", "name", "_autoremap", *CONDITIONS)
        remap_items = {k: v for k, v in opts.items() if k not in options}

        body = self.subtree_body(kind, ref_item, source, path)
        if body is None:
            return None
        body_item, body_source, identity = body
        if identity in stack:
            chain = " -> ".join(label for _, label in stack + [identity])
            self.problem(ref_item.loc, path, f"subtree '{identity[1]}' includes itself ({chain})")
            return None

        inner = _Scope(f"{path}/", {}, scope, autoremap)
        seeds: dict[str, Any] = {}
        written: dict[str, Any] = {}
        ok = True
        for key, item in remap_items.items():
            if not _KEY_NAME.fullmatch(key) or key.startswith("@"):
                self.problem(item.loc, path, f"SubTree: {key!r} is not a valid entry name to remap")
                ok = False
                continue
            substituted, _ = self.substitute(item, source.file.parent, path)
            if substituted is None:
                ok = False
                continue
            written[key] = substituted.plain()
            ref = _REF.fullmatch(substituted.value) if isinstance(substituted.value, str) else None
            if ref is None:
                value = substituted.value
                try:  # a literal seeds the subtree's entry through the same checks as a port's (finite, bounded)
                    seeds[key] = (
                        convert_text(value, object)
                        if substituted.textual and isinstance(value, str)
                        else convert(written[key], object)
                    )
                except ValueError as exc:
                    self.problem(item.loc, path, f"SubTree: remap '{key}': {exc}")
                    ok = False
                    continue
                inner.locals.add(key)
            elif ref.group(2):
                self.problem(item.loc, path, f"SubTree: remap '{key}' cannot point at a field ({substituted.value})")
                ok = False
            else:
                inner.remaps[key] = scope.resolve(key if ref.group(1) == "=" else ref.group(1))
        child = self.node(body_item, inner, path, body_source, stack + [identity], depth + 1, _Siblings())
        for key in written:
            if key not in inner.used:
                self.problem(
                    remap_items[key].loc,
                    path,
                    f"SubTree: subtree '{identity[1]}' has no entry '{key}'{_suggest(key, sorted(inner.used))}",
                )
                ok = False
        if child is None or not ok:
            return None
        use = SubtreeUse(
            id=identity[1],
            source=identity[0],
            file=ref_item.value if kind == "file" else None,
            remaps=written,
            autoremap=autoremap,
            seeds={inner.prefix + key: value for key, value in seeds.items()},
        )
        if conditions is None:
            return None
        return NodeSpec("SubTree", cls, name, path, loc, {}, [child], use, conditions)

    def subtree_body(
        self, kind: str, ref: Item, source: _Source, path: str
    ) -> tuple[Item, _Source, tuple[Path, str]] | None:
        """The root node item of the referenced subtree, its source file, and its identity."""
        if kind == "file":
            return self.file_body(ref.value, ref.loc, source, path)
        for owner in self._visible(source):
            if ref.value in owner.subtrees:
                break
            if ref.value == owner.id and owner.root is not None:  # a tree naming itself, an includer or an include
                return owner.root, owner, (owner.file, owner.id)
        else:
            visible = list(self._visible(source))
            known = sorted(set().union(*(s.subtrees for s in visible)) | {s.id for s in visible if s.root is not None})
            self.problem(ref.loc, path, f"unknown subtree id '{ref.value}'{_suggest(ref.value, known)}")
            return None
        definition = owner.subtrees[ref.value]
        if not isinstance(definition.value, dict) or set(definition.value) not in ({"file"}, {"root"}):
            self.problem(
                definition.loc, path, f"subtree '{ref.value}' must be defined as {{file: PATH}} or {{root: NODE}}"
            )
            return None
        if "root" in definition.value:
            return definition.value["root"], owner, (owner.file, ref.value)
        file_item, _ = self.substitute(definition.value["file"], owner.file.parent, path)
        if file_item is None:
            return None
        if not isinstance(file_item.value, str):
            self.problem(file_item.loc, path, f"subtree '{ref.value}': 'file' must be a path")
            return None
        found = self.file_body(file_item.value, file_item.loc, owner, path)
        if found is None:
            return None
        body, body_source, _ = found
        return body, body_source, (body_source.file, ref.value)

    def file_body(self, text: str, loc: Location, source: _Source, path: str):
        file = self.tree_file(text, loc, source, path)
        included = None if file is None else self.read_source(file, loc, source)
        if included is None or included.root is None:
            return None
        return included.root, included, (included.file, included.id)

    def tree_file(self, text: str, loc: Location, source: _Source, path: str) -> Path | None:
        """A tree file another names (a subtree's ``file``, an include): next to the naming file
        or among the built-in trees, and inside the main tree's folder or a subtree root."""
        try:
            tried = [(source.file.parent / text).resolve(), (BUILTIN_TREES / text).resolve()]
        except (OSError, ValueError, RuntimeError) as exc:
            self.problem(loc, path, f"not a usable subtree file name: {text!r} ({exc})")
            return None
        file = next((t for t in tried if _is_file(t)), None)
        if file is None:
            self.problem(
                loc, path, f"subtree file not found: {text} (looked in {', '.join(display_path(t) for t in tried)})"
            )
            return None
        *_, top = self._chain(source)
        roots = [top.file.parent, BUILTIN_TREES, *self.subtree_roots]
        if not any(file.is_relative_to(root) for root in roots):
            self.problem(
                loc, path, f"subtree file {text} is outside the tree's folder and the subtree roots (--subtrees DIR)"
            )
            return None
        return file

    @staticmethod
    def _chain(source: _Source | None):
        while source is not None:
            yield source
            source = source.parent

    def _visible(self, source: _Source):
        """The sources whose trees a subtree id may name from ``source``: it, the files that
        included or used it, and every file any of them includes."""
        seen: set[Path] = set()
        pending = list(self._chain(source))
        while pending:
            owner = pending.pop(0)
            if owner.file not in seen:
                seen.add(owner.file)
                yield owner
                pending.extend(owner.includes)


def _subtree_default_name(opts: dict[str, Item]) -> str:
    ref = opts.get("id") or opts.get("file")
    if ref is not None and isinstance(ref.value, str) and ref.value and "$" not in ref.value:
        return Path(ref.value).stem if "file" in opts else ref.value.replace("/", "_")
    return "SubTree"


_BRACES = re.compile(r"\{\{|\}\}|\{")


def _unescape_braces(text: str) -> str | None:
    """``{{`` and ``}}`` become braces; a lone ``{`` is a mistake (None)."""
    if "{" not in text and "}}" not in text:
        return text
    out, last = [], 0
    for match in _BRACES.finditer(text):
        if match.group() == "{":
            return None
        out += [text[last : match.start()], match.group()[0]]
        last = match.end()
    return "".join(out) + text[last:]
