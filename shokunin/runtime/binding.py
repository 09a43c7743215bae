"""Resolving each node of a tree: its type, its name and path, its ports bound, its conditions compiled.

A node is a one-key mapping ``{Type: {options}}`` (or a bare type). Its type comes from the
registry, and nothing else is ever imported; every option must be a port the class declares.
A port gets a :class:`~shokunin.runtime.blackboard.Binding`: a literal converted to the port's
type now, or a ``{key}`` resolved to an absolute blackboard key through the node's scope. So a
running node reads a port with one lookup, and a wrong option, type or path is a load error.
A ``SubTree`` is handed to :mod:`~shokunin.runtime.subtrees`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from shokunin.runtime import registry
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.document import MAX_DEPTH, Item
from shokunin.runtime.errors import Location
from shokunin.runtime.node import CONDITIONS
from shokunin.runtime.params import Params
from shokunin.runtime.ports import Port, convert, convert_text, type_name
from shokunin.runtime.problems import Problems, suggest
from shokunin.runtime.scopes import KEY_NAME, REF, Scope, Where, Written
from shokunin.runtime.script import Script, ScriptSyntaxError, compile_script
from shokunin.runtime.subtrees import Subtrees
from shokunin.runtime.tree_files import PACKAGE_DIR, TreeFiles, display_path
from shokunin.runtime.tree_spec import NodeSpec

MAX_NODES = 100_000  # a subtree used inside subtrees can multiply; beyond this it is a mistake
STRUCTURE_KEYS = ("name", "children", "child")


class Siblings:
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


class Binder:
    """Resolves the nodes of one pass over a tree, counting them against MAX_NODES."""

    def __init__(self, problems: Problems, params: Params, files: TreeFiles):
        self.problems = problems
        self.params = params
        self.subtrees = Subtrees(problems, params, files)
        self.count = 0

    def tree(self, item: Item, where: Where, parent_path: str = "") -> NodeSpec | None:
        """A node with no siblings: the root of the tree, or of a subtree's body."""
        return self.node(item, where, parent_path, Siblings())

    def node(self, item: Item, where: Where, parent_path: str, siblings: Siblings) -> NodeSpec | None:
        problem = self.problems.add
        if where.depth > MAX_DEPTH:
            problem(item.loc, parent_path, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        self.count += 1
        if self.count > MAX_NODES:
            if self.count == MAX_NODES + 1:
                problem(item.loc, parent_path, f"tree expands to more than {MAX_NODES} nodes")
            return None
        if isinstance(item.value, str):
            type_item, options = item, Item({}, item.loc)  # shorthand: a bare node type
        elif isinstance(item.value, dict) and len(item.value) == 1:
            ((type_name_, options),) = item.value.items()
            type_item = Item(type_name_, item.key_loc(type_name_))
        else:
            problem(item.loc, parent_path, "a node is a one-key mapping {NodeType: {ports and options}}")
            return None
        node_type = type_item.value
        if not isinstance(node_type, str):
            problem(item.loc, parent_path, f"a node type must be a name, got {node_type!r}")
            return None
        type_path = f"{parent_path}/{node_type}" if parent_path else node_type
        cls = registry.node_class(node_type)
        if cls is None:
            problem(
                type_item.loc, type_path, f"unknown node type '{node_type}'{suggest(node_type, registry.node_types())}"
            )
            return None
        if options.value is None:
            options = Item({}, options.loc)
        if not isinstance(options.value, dict):
            problem(options.loc, type_path, f"options must be a mapping, got {options.value!r}")
            return None
        opts: dict[str, Item] = {}
        for key, value in options.value.items():
            if isinstance(key, str):
                opts[key] = value
            else:
                problem(options.key_loc(key), type_path, f"option names are strings, got {key!r}")

        default_name = node_type
        if node_type == "SubTree":
            default_name = _subtree_default_name(opts)
        name = self._name(opts.get("name"), default_name, where, parent_path)
        unique = siblings.claim(name)
        path = f"{parent_path}/{unique}" if parent_path else unique
        head = "" if name == node_type else f"{node_type}: "  # the path names the type already
        written = Written(node_type, cls, name, path, type_item.loc, options, opts, head)
        if node_type == "SubTree":
            return self.subtrees.expand(written, where, self)
        return self._plain(written, where)

    def _name(self, item: Item | None, default: str, where: Where, path: str) -> str:
        if item is None:
            return default
        substituted, _ = self.params.substitute(item, where.source.file.parent, path)
        if substituted is None:
            return default
        item = substituted
        if isinstance(item.value, (str, int, float)) and not isinstance(item.value, bool) and str(item.value):
            name = str(item.value)
            if "/" not in name:
                return name
        self.problems.add(item.loc, path, f"name must be a non-empty string without '/', got {item.plain()!r}")
        return default

    def _plain(self, node: Written, where: Where) -> NodeSpec | None:
        """A node that is not a SubTree: its children resolved below it."""
        problem, opts, path, head = self.problems.add, node.options, node.path, node.head
        least, most = node.cls.CHILDREN
        child_items: list[Item] = []
        for key in ("children", "child"):
            if key in opts:
                wanted = None if most == 0 else "child" if most == 1 else "children"
                if key != wanted:
                    expected = f"(it takes '{wanted}')" if wanted else "(it is a leaf and takes none)"
                    problem(node.item.key_loc(key), path, f"{head}unknown option '{key}' {expected}")
                elif key == "children":
                    if not isinstance(opts[key].value, list):
                        problem(opts[key].loc, path, f"{head}'children' must be a list of nodes")
                    else:
                        child_items = list(opts[key].value)
                else:
                    child_items = [opts[key]]
        conditions = self.conditions(opts, head, path, where)
        ports = self._ports(node, where)
        children = []
        if child_items:
            siblings, below = Siblings(), where.below()
            children = [self.node(child, below, path, siblings) for child in child_items]
        if len(child_items) < least or (most is not None and len(child_items) > most):
            if most == 1:
                problem(node.loc, path, f"{node.type} takes exactly one child (option 'child')")
            else:
                problem(node.loc, path, f"{node.type} needs at least {least} child (option 'children')")
        if ports is None or conditions is None or any(c is None for c in children):
            return None
        for message in node.cls.check_ports(ports, len(children)):
            problem(node.loc, path, f"{head}{message}")
        return NodeSpec(node.type, node.cls, node.name, path, node.loc, ports, children, conditions=conditions)  # type: ignore[arg-type]

    def conditions(self, opts: dict[str, Item], head: str, path: str, where: Where) -> dict[str, Script] | None:
        """A node's pre- and post-conditions (``_failureIf`` …), compiled; None if one is wrong."""
        found: dict[str, Script] = {}
        ok = True
        for key in CONDITIONS:
            if key in opts:
                substituted, _ = self.params.substitute(opts[key], where.source.file.parent, path)
                binding = (
                    None
                    if substituted is None
                    else self._script(substituted.value, substituted.loc, path, f"{head}'{key}'", where.scope)
                )
                if binding is None:
                    ok = False
                else:
                    found[key] = binding.literal
        return found if ok else None

    def _ports(self, node: Written, where: Where) -> dict[str, Binding] | None:
        """Every port of the node's class: given, defaulted or, for an output, unconnected."""
        cls, head, path, scope = node.cls, node.head, node.path, where.scope
        bindings: dict[str, Binding] = {}
        ok = True
        for key, item in node.item.value.items():
            if key in STRUCTURE_KEYS or key in CONDITIONS or not isinstance(key, str):
                continue
            port = cls.PORT_MAP.get(key)
            if port is None:
                ok = False
                names = [p.name for p in cls.PORTS] + ["name"]
                self.problems.add(node.item.key_loc(key), path, f"{head}unknown option '{key}'{suggest(key, names)}")
                continue
            binding = self._bind(port, item, node, where)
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
                self.problems.add(
                    node.loc, path, f"{head}missing required port '{port.name}' ({type_name(port.type)}{doc})"
                )
            elif isinstance(port.default, str) and (ref := REF.fullmatch(port.default)) and not ref.group(2):
                name = port.name if ref.group(1) == "=" else ref.group(1)  # BT.CPP v4: a default remapped to an entry
                bindings[port.name] = Binding(key=scope.resolve(name), written=port.default)
            else:
                bindings[port.name] = Binding(literal=port.default)
        return bindings if ok else None  # type: ignore[return-value]

    def _bind(self, port: Port, item: Item, node: Written, where: Where) -> Binding | None:
        """One port as written: a ``{key}``, an entry name, a script or a literal of its type."""
        problem, path, scope = self.problems.add, node.path, where.scope
        substituted, base = self.params.substitute(item, where.source.file.parent, path)
        if substituted is None:
            return None
        item = substituted
        value = item.value if isinstance(item.value, str) else item.plain()
        what = f"{node.head}port '{port.name}'"
        if port.type is Script:
            return self._script(value, item.loc, path, what, scope)
        if isinstance(value, str):
            ref = REF.fullmatch(value)
            if ref is not None:
                name = port.name if ref.group(1) == "=" else ref.group(1)
                fields = tuple(ref.group(2).split(".")[1:])
                if fields and port.writes:
                    problem(item.loc, path, f"{what} writes, so it cannot name a field ({value})")
                    return None
                return Binding(key=scope.resolve(name), fields=fields, written=value, given=True)
            if port.bare_key:
                if KEY_NAME.fullmatch(value):
                    return Binding(key=scope.resolve(value), written=value, given=True)
                problem(item.loc, path, f"{what} names a blackboard entry; {value!r} is not a valid name")
                return None
        if port.writes:
            problem(item.loc, path, f"{what} is an output and needs a {{key}} to write to, got {value!r}")
            return None
        if isinstance(value, str):
            value = _unescape_braces(value)
            if value is None:
                problem(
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
            problem(item.loc, path, f"{what}: {exc}")
            return None
        if port.type is Path:
            literal = self._find_path(literal, base, port, item.loc, path, what)
            if literal is None:
                return None
        written = item.value if isinstance(item.value, str) else item.plain()
        return Binding(literal=literal, written=written, given=True)

    def _script(self, code: Any, loc: Location, path: str, what: str, scope: Scope) -> Binding | None:
        """A script port: compiled now, its entry names resolved through the scope."""
        try:
            compiled = compile_script(code if isinstance(code, str) else str(code), scope.resolve)
        except ScriptSyntaxError as exc:
            self.problems.add(loc, path, f"{what}: {exc} of {code!r}")
            return None
        return Binding(literal=compiled, written=code, given=True)

    def _find_path(self, text: str, base: Path, port: Port, loc: Location, path: str, what: str) -> Path | None:
        """A path port's file: as written if absolute, else next to the file that set it, else in
        the package; a file only written to need not exist yet."""
        try:
            candidate = Path(text).expanduser()
            tried = (
                [candidate]
                if candidate.is_absolute()
                else [(base / candidate).resolve(), (PACKAGE_DIR / candidate).resolve()]
            )
            found = next((option for option in tried if option.exists()), None)
        except (OSError, ValueError, RuntimeError) as exc:
            self.problems.add(loc, path, f"{what}: not a usable path: {text!r} ({exc})")
            return None
        if found is not None:
            return found
        if not port.reads:
            return tried[0]
        self.problems.add(
            loc, path, f"{what}: file not found: {text} (looked in {', '.join(display_path(t) for t in tried)})"
        )
        return None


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
