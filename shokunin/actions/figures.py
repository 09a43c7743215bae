"""A workflow's figures (strokes drawn, coverage, planning time…) travel through the tree: each
node that measures something has an InOut port ``figures``, remapped by default to the entry
``{figures}``, and the tree names that entry in its ``result`` list, so the runner writes it into
the ``result`` event whatever the outcome.

An asynchronous action measures on its worker thread, where the blackboard is out of reach, so it
notes what it measured in a :class:`Figures` and the node merges that into the entry on the tick
thread when the work ends.
"""

from __future__ import annotations

from typing import Any

from shokunin.runtime.ports import InOut

FIGURES = InOut("figures", dict, "{figures}", "the run's figures (the tree's result): this node adds its own")


class Figures:
    """What a node measured, as operations replayed in order onto the run's figures."""

    def __init__(self) -> None:
        self._operations: list[tuple[str, str, Any]] = []

    def set(self, **values: Any) -> None:
        """Set figures (the latest value wins)."""
        self._operations += [("set", name, value) for name, value in values.items()]

    def first(self, name: str, value: Any) -> None:
        """Set a figure unless a value is there already (the first time something happened)."""
        self._operations.append(("first", name, value))

    def append(self, name: str, value: Any) -> None:
        """Add a value to a list figure (one per detection, per pen…)."""
        self._operations.append(("append", name, value))

    def add(self, name: str, amount: float, digits: int = 3) -> None:
        """Add to a summed figure (seconds spent planning…), rounded to ``digits``."""
        self._operations.append(("add", name, (amount, digits)))

    def count(self, name: str, key: str) -> None:
        """Count one more ``key`` in a mapping figure (recoveries by kind)."""
        self._operations.append(("count", name, key))

    def appended(self) -> list[tuple[str, Any]]:
        """The values added to list figures, in order."""
        return [(name, value) for operation, name, value in self._operations if operation == "append"]

    def __bool__(self) -> bool:
        return bool(self._operations)

    def merged(self, figures: dict[str, Any]) -> dict[str, Any]:
        """A new figures mapping: ``figures`` with these operations applied."""
        merged = dict(figures)
        for operation, name, value in self._operations:
            if operation == "set":
                merged[name] = value
            elif operation == "first":
                merged.setdefault(name, value)
            elif operation == "append":
                merged[name] = [*merged.get(name, []), value]
            elif operation == "add":
                amount, digits = value
                merged[name] = round(merged.get(name, 0.0) + amount, digits)
            else:
                counts = dict(merged.get(name, {}))
                counts[value] = counts.get(value, 0) + 1
                merged[name] = counts
        return merged


def record(node, figures: Figures) -> None:
    """Merge ``figures`` into the node's ``figures`` entry (on the tick thread); each value added
    to a list figure (one a view, one a bend) is also a ``figure`` journal event, so that a live
    view plots it as it comes."""
    node.set("figures", figures.merged(node.get("figures", {})))
    for name, value in figures.appended():
        node.context.emit("figure", node=node.path, name=name, value=value)


def recovery(node, kind: str, **details: Any) -> None:
    """A ``recovery`` journal event (on the tick thread), counted by kind in the result's
    ``recoveries``; its ``cause`` is the failure it recovers from (the latest node that failed,
    and why)."""
    failed = node.context.last_failure
    cause = {"cause": {"node": failed[0], "message": failed[1]}} if failed else {}
    node.context.emit("recovery", node=node.path, kind=kind, **details, **cause)
    counted = Figures()
    counted.count("recoveries", kind)
    record(node, counted)


GEOMETRY_POINTS = 4_000  # the most points of one series a ``geometry`` event carries
GEOMETRY_TRIANGLES = 10_000  # the most triangles of one of its meshes (more are decimated)


def geometry(title: str, **series: dict[str, Any]) -> dict[str, Any]:
    """The fields of a ``geometry`` journal event, a picture in 3D (world or part frame, m,
    rounded to 0.1 mm): ``points`` and ``lines`` map a label to an (N, 3) array (``lines``: or
    a list of arrays, one polyline each), ``meshes`` a label to (vertices, triangles); ``figures``
    what the picture measured (an RMSE). Each series is thinned to GEOMETRY_POINTS, each mesh
    decimated to GEOMETRY_TRIANGLES."""
    import numpy as np

    def thinned(points) -> list:
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        step = max(1, -(-len(points) // GEOMETRY_POINTS))
        kept = points[::step] if (len(points) - 1) % step == 0 else np.vstack([points[::step], points[-1:]])
        return np.round(kept, 4).tolist()  # a line keeps its ends

    fields: dict[str, Any] = {"title": title, "figures": series.pop("figures", {})}
    for label, points in series.pop("points", {}).items():
        fields.setdefault("points", {})[label] = thinned(points)
    for label, lines in series.pop("lines", {}).items():
        lines = [lines] if isinstance(lines, np.ndarray) else lines  # one line, or a list of them
        fields.setdefault("lines", {})[label] = [thinned(line) for line in lines]
    for label, (vertices, triangles) in series.pop("meshes", {}).items():
        if len(triangles) > GEOMETRY_TRIANGLES:
            from shokunin.skills.geometry.meshes import as_mesh, open3d_mesh

            vertices, triangles = as_mesh(
                open3d_mesh((vertices, triangles)).simplify_quadric_decimation(GEOMETRY_TRIANGLES)
            )
        fields.setdefault("meshes", {})[label] = {
            "vertices": np.round(np.asarray(vertices, dtype=float), 4).tolist(),
            "triangles": np.asarray(triangles, dtype=int).tolist(),
        }
    if series:
        raise ValueError(f"geometry: unknown series {sorted(series)}")
    return fields
