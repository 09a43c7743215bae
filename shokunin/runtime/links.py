"""The link check: the ports one blackboard entry links agree on its type, when the tree loads.

A ``{key}`` given to an output port and to an input port links them through the blackboard.
Where both declare a type (not ``any``), what the writer may write must be what the reader
accepts (:func:`~shokunin.runtime.ports.accepts`: a subclass, or an int for a float), or the
tree is refused naming both ports, rather than failing the read only when the reader first runs,
maybe an hour into the run. A port typed by a dotted name (``"pinocchio.SE3"``) is compared by
its class's name, so that loading imports no library.
"""

from __future__ import annotations

from typing import Any

from shokunin.runtime.ports import Port, type_name
from shokunin.runtime.problems import Problems
from shokunin.runtime.tree_spec import NodeSpec


def check_links(root: NodeSpec, problems: Problems) -> None:
    """Add a problem for each input port whose entry a port of another type writes."""
    writers: dict[str, dict[Any, tuple[NodeSpec, Port]]] = {}  # entry → a writer of each type written to it
    readers: list[tuple[NodeSpec, Port, str]] = []
    for node in root.walk():
        for name, binding in node.ports.items():
            port = node.cls.PORT_MAP.get(name)
            if port is None or binding.key is None or port.type is object:
                continue
            if port.writes:
                writers.setdefault(binding.key, {}).setdefault(port.type, (node, port))
            if port.reads and not binding.fields:  # a field's type is not declared anywhere
                readers.append((node, port, binding.key))
    for node, port, key in readers:
        for written, (writer, out) in writers.get(key, {}).items():
            if not fits(written, port.type):
                problems.add(
                    node.loc,
                    node.path,
                    f"port '{port.name}' expects {type_name(port.type)}, but entry '{key}' is written by "
                    f"{writer.path}'s port '{out.name}' as {type_name(written)}",
                )
                break


def fits(written: Any, read: Any) -> bool:
    """Whether a value of port type ``written`` may be read by a port of type ``read``."""
    if written is bool and read in (int, float):
        return False  # accepts() takes no bool for a number
    if written is object or read is object or written == read or (read is float and written is int):
        return True
    if isinstance(written, type) and isinstance(read, type):
        return issubclass(written, read)
    return type_name(written) == type_name(read)
