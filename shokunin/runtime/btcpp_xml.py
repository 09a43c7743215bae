"""BehaviorTree.CPP v4 XML: read a Groot2 tree, write a tree that Groot2 opens.

Reading turns the XML into the same located items a YAML tree file gives (``tree``,
``subtrees``, ``root``), so one loader checks both and the errors have the same form. BT.CPP's
own names are mapped onto shokunin's: ``RetryUntilSuccessful`` is ``Retry``, ``SequenceStar``
is ``SequenceWithMemory``, ``Timeout msec`` is ``Timeout seconds``, and the generic
``<Action ID="...">`` form names the node type by its ID.

py_trees ships an experimental BT.CPP XML parser (``py_trees.parsers.behaviour_tree_xml``); it
is not used because it builds only ``PortsMixin`` nodes, keeps no line numbers (ElementTree) and
stops at the first error, where shokunin reports every problem with its place.
"""

from __future__ import annotations

import json
import math
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from shokunin.runtime import registry
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.document import MAX_DEPTH, Item
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.ports import REQUIRED, Port, convert_text
from shokunin.runtime.script import Script

if TYPE_CHECKING:
    from shokunin.runtime.loader import NodeSpec, TreeSpec

IMPORT_NAMES = {"RetryUntilSuccessful": "Retry", "SequenceStar": "SequenceWithMemory"}
EXPORT_NAMES = {"Retry": "RetryUntilSuccessful"}
GENERIC_TAGS = ("Action", "Condition", "Control", "Decorator")
# Node types that BT.CPP itself provides; every other type goes into the TreeNodesModel.
BTCPP_BUILTINS = {
    "Sequence",
    "ReactiveSequence",
    "SequenceWithMemory",
    "Fallback",
    "ReactiveFallback",
    "Parallel",
    "Retry",
    "Repeat",
    "Timeout",
    "Inverter",
    "ForceSuccess",
    "ForceFailure",
    "RunOnce",
    "SubTree",
    "AlwaysSuccess",
    "AlwaysFailure",
    "SetBlackboard",
    "Sleep",
    "Script",
    "ScriptCondition",
    "Precondition",
    "IfThenElse",
    "WhileDoElse",
    "Switch2",
    "Switch3",
    "Switch4",
    "Switch5",
    "Switch6",
    "ParallelAll",
    "KeepRunningUntilFailure",
    "Delay",
    "UnsetBlackboard",
    "WasEntryUpdated",
    "SkipUnlessUpdated",
    "WaitValueUpdate",
}
CPP_TYPES = {"str": "std::string", "path": "std::string", "float": "double", "int": "int", "bool": "bool"}


@dataclass
class _Element:
    tag: str
    attrs: dict[str, str]
    loc: Location
    children: list[_Element] = field(default_factory=list)


def _parse(text: str, file: str) -> _Element:
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_Element] = []
    top: list[_Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        element = _Element(tag, attrs, Location(file, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1))
        (stack[-1].children if stack else top).append(element)
        stack.append(element)
        if len(stack) > MAX_DEPTH:
            raise LoadError([Problem(element.loc, "", f"XML nested deeper than {MAX_DEPTH} levels")])

    def doctype(name: str, *_: object) -> None:  # entities are BT.CPP's neither: no expansion, no external file
        loc = Location(file, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)
        raise LoadError([Problem(loc, "", "a DOCTYPE (entities, DTD) is not allowed in a tree file")])

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    parser.StartDoctypeDeclHandler = doctype
    try:
        parser.Parse(text, True)
    except xml.parsers.expat.ExpatError as exc:
        loc = Location(file, exc.lineno, exc.offset + 1)
        raise LoadError([Problem(loc, "", f"XML syntax: {xml.parsers.expat.errors.messages[exc.code]}")]) from None
    return top[0]


def read_xml(text: str, file: str, needs_main: bool = True) -> Item:
    """Parse BT.CPP v4 XML into the items of a tree file (``tree``, ``subtrees``, ``root``,
    ``include``). A file only included (``needs_main`` false) may hold several trees and no
    ``main_tree_to_execute``: all are then its subtrees."""
    root = _parse(text, file)
    problems: list[Problem] = []
    if root.tag != "root":
        raise LoadError([Problem(root.loc, "", f'expected <root BTCPP_format="4">, got <{root.tag}>')])
    if root.attrs.get("BTCPP_format", "4") != "4":
        problems.append(
            Problem(root.loc, "", f"BTCPP_format {root.attrs['BTCPP_format']!r} is not supported (expected 4)")
        )
    trees: dict[str, Item] = {}
    includes: list[Item] = []
    for element in root.children:
        if element.tag in ("TreeNodesModel",):
            continue  # the registry is the model; ports are checked against it
        if element.tag == "include":
            if set(element.attrs) != {"path"}:
                problems.append(Problem(element.loc, "", "<include> takes exactly a 'path' (no ros_pkg)"))
            else:
                includes.append(Item(element.attrs["path"], element.loc, textual=True))
            continue
        if element.tag != "BehaviorTree":
            problems.append(
                Problem(element.loc, "", f"<{element.tag}> is not supported here (expected <BehaviorTree>)")
            )
            continue
        tree_id = element.attrs.get("ID")
        if not tree_id:
            problems.append(Problem(element.loc, "", "<BehaviorTree> needs an ID"))
        elif tree_id in trees:
            problems.append(Problem(element.loc, tree_id, f"a second <BehaviorTree> with ID {tree_id!r}"))
        elif len(element.children) != 1:
            problems.append(Problem(element.loc, tree_id, "<BehaviorTree> holds exactly one root node"))
        else:
            trees[tree_id] = _node(element.children[0], problems)
    main = root.attrs.get("main_tree_to_execute") or (next(iter(trees)) if len(trees) == 1 else None)
    if not trees and needs_main:
        problems.append(Problem(root.loc, "", "no <BehaviorTree> in the file"))
    elif main is None and needs_main:
        problems.append(Problem(root.loc, "", f"several trees ({', '.join(trees)}) and no main_tree_to_execute"))
    elif main is not None and main not in trees:
        problems.append(
            Problem(root.loc, "", f"main_tree_to_execute {main!r} names none of the trees ({', '.join(trees)})")
        )
    if problems:
        raise LoadError(problems)
    subtrees = {tid: Item({"root": node}, node.loc) for tid, node in trees.items() if tid != main}
    items = {"tree": Item(main or Path(file).stem, root.loc), "subtrees": Item(subtrees, root.loc)}
    if main is not None:
        items["root"] = trees[main]
    if includes:
        items["include"] = Item(includes, root.loc)
    return Item(items, root.loc)


def _node(element: _Element, problems: list[Problem]) -> Item:
    node_type = element.tag
    attrs = dict(element.attrs)
    if node_type in GENERIC_TAGS and "ID" in attrs:
        node_type = attrs.pop("ID")
    elif node_type == "SubTree" and "ID" in attrs:
        attrs["id"] = attrs.pop("ID")
    node_type = IMPORT_NAMES.get(node_type, node_type)
    options = {key: Item(value, element.loc, textual=True) for key, value in attrs.items()}
    if node_type == "Timeout" and "msec" in options:
        msec = options.pop("msec").value
        try:
            milliseconds = float(msec)
        except ValueError:
            milliseconds = math.nan
        if milliseconds > 0:
            options["seconds"] = Item(milliseconds / 1000.0, element.loc)
        elif msec.startswith("{"):
            problems.append(
                Problem(element.loc, "Timeout", f'msec={msec!r}: a {{key}} is only supported as seconds="{{key}}"')
            )
        else:
            problems.append(
                Problem(element.loc, "Timeout", f"msec must be a positive number of milliseconds, got {msec!r}")
            )
    children = [_node(child, problems) for child in element.children]
    cls = registry.node_class(node_type)
    if children:
        if cls is not None and cls.CHILDREN[1] == 1:
            if len(children) > 1:
                problems.append(Problem(element.loc, node_type, f"{node_type} takes exactly one child element"))
            options["child"] = children[0]
        else:
            options["children"] = Item(children, element.loc)
    return Item({node_type: Item(options, element.loc)}, element.loc)


# -- export -----------------------------------------------------------------------------------


def attribute_text(value: object) -> str:
    """A port value as BT.CPP XML attribute text (booleans as true/false, collections as JSON)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (str, int, float)):
        return str(value)
    if isinstance(value, Path):
        return str(value)
    return json.dumps(value)  # JSON is YAML: read back as the same value (null, lists, mappings)


def _port_text(binding: Binding, port: Port) -> str:
    """A port's value as attribute text that reads back as the same value: a reference or a
    string as written (its ``{{`` escapes kept), other literals as JSON with their braces escaped.
    A string for an ``any`` port is quoted where the reader would parse it as something else."""
    if isinstance(binding.literal, Script):
        return binding.literal.btcpp_text()
    written = binding.written
    if isinstance(written, str) and (binding.key is not None or port.type is not object or _reads_as_text(binding)):
        return written
    text = json.dumps(binding.literal) if isinstance(written, str) else attribute_text(written)
    return text.replace("{", "{{").replace("}", "}}")


def _reads_as_text(binding: Binding) -> bool:
    try:
        return convert_text(binding.literal, object) == binding.literal
    except ValueError:
        return False


def _attributes(spec: NodeSpec, xml_id: str | None) -> dict[str, str]:
    attrs: dict[str, str] = {}
    if spec.subtree is not None:
        attrs["ID"] = xml_id
    if spec.name != (spec.subtree.id if spec.subtree else spec.type):
        attrs["name"] = spec.name
    for port_name, binding in spec.ports.items():
        if not binding.given:
            continue
        if spec.type == "Timeout" and port_name == "seconds" and binding.key is None:
            attrs["msec"] = str(max(1, round(binding.literal * 1000)))  # BT.CPP: whole milliseconds
        else:
            attrs[port_name] = _port_text(binding, spec.cls.PORT_MAP[port_name])
    attrs.update({key: script.btcpp_text() for key, script in spec.conditions.items()})
    if spec.subtree is not None:
        attrs.update({key: attribute_text(value) for key, value in spec.subtree.remaps.items()})
        if spec.subtree.autoremap:
            attrs["_autoremap"] = "true"
    return attrs


class _SubtreeIds:
    """XML IDs for subtree definitions: the subtree's id, made unique where two definitions
    (from different files) share one, or one shares the main tree's."""

    def __init__(self, main_id: str):
        self.taken = {main_id}
        self.ids: dict[tuple[Path, str], str] = {}
        self.bodies: dict[str, NodeSpec] = {}

    def of(self, spec: NodeSpec) -> str:
        use = spec.subtree
        identity = (use.source, use.id)
        if identity not in self.ids:
            xml_id, n = use.id, 1
            while xml_id in self.taken:
                n += 1
                xml_id = f"{use.id}_{n}"
            self.taken.add(xml_id)
            self.ids[identity] = xml_id
            self.bodies[xml_id] = spec.children[0]
        return self.ids[identity]


def _write_node(spec: NodeSpec, depth: int, lines: list[str], subtrees: _SubtreeIds) -> None:
    tag = EXPORT_NAMES.get(spec.type, spec.type)
    xml_id = subtrees.of(spec) if spec.subtree is not None else None
    attrs = "".join(f" {key}={quoteattr(value)}" for key, value in _attributes(spec, xml_id).items())
    pad = "  " * depth
    if spec.subtree is not None:
        lines.append(f"{pad}<{tag}{attrs}/>")
    elif not spec.children:
        lines.append(f"{pad}<{tag}{attrs}/>")
    else:
        lines.append(f"{pad}<{tag}{attrs}>")
        for child in spec.children:
            _write_node(child, depth + 1, lines, subtrees)
        lines.append(f"{pad}</{tag}>")


def _model(types: set[str]) -> list[str]:
    lines = ["  <TreeNodesModel>"]
    for node_type in sorted(types - BTCPP_BUILTINS):
        cls = registry.node_class(node_type)
        tag = {"action": "Action", "condition": "Condition", "control": "Control", "decorator": "Decorator"}[cls.KIND]
        lines.append(f"    <{tag} ID={quoteattr(node_type)}>")
        for port in cls.PORTS:
            kind = {"in": "input_port", "out": "output_port", "inout": "inout_port"}[port.direction]
            type_text = port.describe()["type"]
            attrs = f" name={quoteattr(port.name)} type={quoteattr(CPP_TYPES.get(type_text, type_text))}"
            if port.default is not REQUIRED and port.default is not None:
                attrs += f" default={quoteattr(attribute_text(port.default))}"
            lines.append(f"      <{kind}{attrs}>{_escape(port.doc)}</{kind}>")
        lines.append(f"    </{tag}>")
    lines.append("  </TreeNodesModel>")
    return lines


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def to_xml(tree: TreeSpec) -> str:
    """The tree as BT.CPP v4 XML: main tree, one BehaviorTree per subtree, TreeNodesModel."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<root BTCPP_format="4" main_tree_to_execute={quoteattr(tree.id)}>',
    ]
    subtrees = _SubtreeIds(tree.id)
    bodies = {tree.id: tree.root}
    written = 0
    while written < len(bodies):  # writing a body may find further subtrees
        tree_id, body = list(bodies.items())[written]
        lines.append(f"  <BehaviorTree ID={quoteattr(tree_id)}>")
        _write_node(body, 2, lines, subtrees)
        lines.append("  </BehaviorTree>")
        bodies.update((k, v) for k, v in subtrees.bodies.items() if k not in bodies)
        written += 1
    lines += _model({node.type for node in tree.root.walk()})
    lines.append("</root>")
    return "\n".join(lines) + "\n"
