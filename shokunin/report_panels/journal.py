"""The panels of what every workflow journals: each ``geometry`` event in 3D (the goal against
the true trace, the bent wire against the goal, the scan's mesh) and each number a run added to
step by step (its ``figure`` events)."""

from __future__ import annotations

from typing import Any

from shokunin.report_panels import DATA_ERRORS, cannot_draw, panel


@panel("geometry", order=60)
def geometries(run) -> list[tuple[str, Any]]:
    """A section per ``geometry`` event, under its ``title``; one its data cannot draw says why."""
    sections = []
    for event in run.events:
        if event["event"] == "geometry":
            title = str(event.get("title", "geometry"))
            try:
                sections.append((title, geometry(event)))
            except DATA_ERRORS as exc:
                sections.append((title, cannot_draw(exc)))
    return sections


def geometry(event: dict[str, Any]):
    """A ``geometry`` event in 3D: its meshes, lines and points, its figures in the title."""
    import numpy as np
    import plotly.graph_objects as go

    figure = go.Figure()
    for label, mesh in (event.get("meshes") or {}).items():
        vertices, triangles = np.asarray(mesh["vertices"]).reshape(-1, 3), np.asarray(mesh["triangles"]).reshape(-1, 3)
        figure.add_mesh3d(
            x=vertices[:, 0], y=vertices[:, 1], z=vertices[:, 2],
            i=triangles[:, 0], j=triangles[:, 1], k=triangles[:, 2],
            opacity=0.35, name=label, showlegend=True,
        )  # fmt: skip
    for label, lines in (event.get("lines") or {}).items():
        joined = [point for line in lines for point in [*line, [None, None, None]]]  # None breaks a line
        x, y, z = zip(*joined, strict=True) if joined else ((), (), ())
        figure.add_scatter3d(x=x, y=y, z=z, mode="lines", line={"width": 5}, name=label)
    for label, points in (event.get("points") or {}).items():
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        figure.add_scatter3d(
            x=points[:, 0], y=points[:, 1], z=points[:, 2], mode="markers", marker={"size": 2}, name=label
        )
    measured = ", ".join(f"{k} {v}" for k, v in (event.get("figures") or {}).items())
    figure.update_layout(title=measured or None, scene={"aspectmode": "data"}, height=600)
    return figure


@panel("step by step", order=70)
def series(run) -> list[tuple[str, Any]]:
    """Each number the run added to step by step (a scan's coverage per view, a bend's drag
    fed), from its ``figure`` events, as ``<name> step by step``."""
    import plotly.graph_objects as go

    values: dict[str, list[float]] = {}
    for event in run.events:
        value = event.get("value")
        if event["event"] == "figure" and isinstance(value, (int, float)) and not isinstance(value, bool):
            values.setdefault(event.get("name", "figure"), []).append(value)
    sections = []
    for name, numbers in values.items():
        if len(numbers) > 1:
            steps = list(range(1, len(numbers) + 1))
            figure = go.Figure(go.Scatter(x=steps, y=numbers, mode="lines+markers", name=name))
            figure.update_layout(xaxis_title="step", yaxis_title=name, height=320)
            sections.append((f"{name} step by step", figure))
    return sections
