"""A run as one self-contained web page (``shokunin report RUN -o report.html``), from its MCAP
recording (shokunin.recording) or its journal: what it ran, how it ended, the tree with each
node's last status and time spent, a timeline with the faults and recoveries, and the pictures
the thesis argues with where the run has their data — the force along and across the pen over
each stroke, the goal against the true trace, the bent wire against the goal and the scan's mesh
in 3D (the journal's ``geometry`` events), the springback of each bend, each decision's predicted
gain, the tool's path and the last capture, the figures that grow step by step (coverage per
view). Plots are plotly's, its script inlined: the page needs no network.
"""

from __future__ import annotations

import html
import json
import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

STATUS_COLOURS = {
    "SUCCESS": "#2e7d32",
    "FAILURE": "#c62828",
    "RUNNING": "#f9a825",
    "INVALID": "#757575",
    "SKIPPED": "#90a4ae",
}
MAX_CLOUD_POINTS = 20_000  # a capture drawn in 3D is thinned to this many points
DRAWN_CHANNELS = ("shokunin/sim/ft/state", "/arm/tcp", "/camera/points")  # the bus channels a report draws


@dataclass
class Run:
    """What a report is made of: the journal's events, the bus channels (a recording's), and
    what the run ran with."""

    events: list[dict[str, Any]]
    channels: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def start(self) -> dict[str, Any]:
        return next((e for e in self.events if e["event"] == "start"), {})

    @property
    def result(self) -> dict[str, Any]:
        return next((e for e in reversed(self.events) if e["event"] == "result"), {})


def load_run(path: str | Path) -> Run:
    """A run from its MCAP recording (``.mcap``) or its journal (JSON Lines): the last run a
    journal holds (a journal appends run after run). ValueError naming the file when it holds
    no run."""
    path = Path(path)
    if path.suffix == ".mcap":
        from shokunin.recording import JOURNAL, read_messages

        run = Run(events=[])
        for topic, message, _ in read_messages(path, {JOURNAL, *DRAWN_CHANNELS}):
            if topic == JOURNAL:
                try:
                    run.events.append(_event(message))
                except ValueError as exc:
                    raise ValueError(f"{path}: channel {JOURNAL}: {exc}") from None
            else:
                run.channels.setdefault(topic, []).append(message)
        run.metadata = _mcap_metadata(path)
    else:
        events = []
        for number, line in enumerate(path.read_text().splitlines(), 1):
            try:
                events.append(_event(json.loads(line)))
            except (json.JSONDecodeError, ValueError) as exc:
                raise ValueError(f"{path}:{number}: not a journal line ({getattr(exc, 'msg', exc)})") from None
        starts = [i for i, e in enumerate(events) if e.get("event") == "start"]
        run = Run(events=events[starts[-1] :] if starts else events)
    if not run.events:
        raise ValueError(f"{path}: no journal events: not a run's journal or recording")
    return run


def _event(record: Any) -> dict[str, Any]:
    """``record`` if it is a journal event (an object with a number ``t`` and a string ``event``)."""
    if not (isinstance(record, dict) and isinstance(record.get("event"), str)):
        raise ValueError("an event is an object with a string 'event'")
    if not isinstance(record.get("t"), (int, float)) or isinstance(record["t"], bool):
        raise ValueError("an event has a number 't'")
    return record


def _mcap_metadata(path: Path) -> dict[str, Any]:
    """The recording's metadata ``run``, its values decoded; {} when the file has no summary (a
    killed run)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == "run":
                    return {k: json.loads(v) for k, v in record.metadata.items()}
    except Exception:  # noqa: BLE001 - a file cut off before its summary: the journal's start says enough
        return {}
    return {}


@dataclass
class NodeRecord:
    """A node of the run: how it last ended (SUCCESS or FAILURE; else its last status: a node
    reset to INVALID after it ended, as a loop's children are, keeps how it ended), the seconds
    it spent RUNNING, its recoveries."""

    path: str
    status: str = "INVALID"
    running_s: float = 0.0
    recoveries: list[str] = field(default_factory=list)
    intervals: list[tuple[float, float, str]] = field(default_factory=list)  # (start, end, how it ended)


def node_records(run: Run) -> dict[str, NodeRecord]:
    """Every node the journal names, in the order it first appears."""
    nodes: dict[str, NodeRecord] = {}
    began: dict[str, float] = {}
    end = run.events[-1]["t"]
    for event in run.events:
        path = event.get("node")
        if event["event"] == "status" and path:
            node = nodes.setdefault(path, NodeRecord(path))
            status, t = event["status"], event["t"]
            if status == "RUNNING":
                began.setdefault(path, t)
            elif path in began:
                start = began.pop(path)
                node.running_s += t - start
                node.intervals.append((start, t, status))
            elif status in ("SUCCESS", "FAILURE"):
                node.intervals.append((t, t, status))  # done within one tick
            if status in ("SUCCESS", "FAILURE") or node.status not in ("SUCCESS", "FAILURE"):
                node.status = status
        elif event["event"] == "recovery" and path:
            nodes.setdefault(path, NodeRecord(path)).recoveries.append(event.get("kind", "recovery"))
    for path, start in began.items():  # still running when the journal ends
        nodes[path].running_s += end - start
        nodes[path].intervals.append((start, end, "RUNNING"))
    return nodes


def render(run: Run) -> str:
    """The report's page."""
    from plotly.offline import get_plotlyjs

    nodes = node_records(run)
    sections = [_header(run), _tree(nodes), _figure("timeline", _timeline(run, nodes))]
    sections += [_figure(name, figure) for name, figure in _workflow_figures(run)]
    title = html.escape(f"shokunin report: {run.start.get('tree', 'run')}")
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><link rel='icon' href='data:,'>"
        f"<title>{title}</title><style>{STYLE}</style>"
        f"<script>{get_plotlyjs()}</script></head><body>"
        f"<h1>{title}</h1>{''.join(sections)}</body></html>\n"
    )


STYLE = """
body { font-family: sans-serif; margin: 1.5em; }
table { border-collapse: collapse; } td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: left; }
ul.tree, ul.tree ul { list-style: none; padding-left: 1.2em; }
.badge { display: inline-block; min-width: 5.5em; color: white; border-radius: 3px; padding: 0 4px; margin-right: 6px; }
.time { color: #555; margin-left: 6px; } .recovery { color: #6a1b9a; margin-left: 6px; font-weight: bold; }
"""


def _header(run: Run) -> str:
    start, result = run.start, run.result
    fixed = ("event", "t", "status", "duration_s", "ticks", "message", "wall_s", "lost")
    rows = [
        ("tree", start.get("tree", run.metadata.get("tree"))),
        ("file", start.get("file")),
        ("params", start.get("params", run.metadata.get("params"))),
        ("seed", start.get("seed", run.metadata.get("seed"))),
        ("scene", run.metadata.get("scene")),
        ("faults", run.metadata.get("faults")),
        ("result", result.get("status", "(the run did not end: no result event)")),
        ("message", result.get("message")),
        ("duration_s", result.get("duration_s")),
        ("ticks", result.get("ticks")),
        ("versions", _versions()),
    ]
    rows += [(f"figure: {k}", v) for k, v in result.items() if k not in fixed]
    cells = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_text(v))}</td></tr>" for k, v in rows if v is not None
    )
    return f"<h2>run</h2><table id='header'>{cells}</table>"


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _versions() -> str:
    def version(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "-"

    names = ("shokunin", "py_trees", "eclipse-zenoh", "pin", "mcap")
    return f"python {platform.python_version()}; " + "; ".join(f"{n} {version(n)}" for n in names)


def _tree(nodes: dict[str, NodeRecord]) -> str:
    """The nodes as a nested list under their paths' parents, each with its last status, time
    spent RUNNING and recoveries."""
    children: dict[str, list[str]] = {}
    roots = []
    for path in nodes:
        parent = path.rsplit("/", 1)[0] if "/" in path else None
        while parent is not None and parent not in nodes:  # a parent the journal never named
            parent = parent.rsplit("/", 1)[0] if "/" in parent else None
        (children.setdefault(parent, []) if parent is not None else roots).append(path)

    def item(path: str) -> str:
        node = nodes[path]
        colour = STATUS_COLOURS.get(node.status, "#757575")
        recovered = (
            f"<span class='recovery'>⟲ {html.escape(', '.join(node.recoveries))}</span>" if node.recoveries else ""
        )
        inner = "".join(item(child) for child in children.get(path, []))
        return (
            f"<li data-node='{html.escape(path, quote=True)}' data-status='{node.status}'"
            f" data-recoveries='{len(node.recoveries)}'><span class='badge' style='background:{colour}'>"
            f"{node.status}</span>{html.escape(path.rsplit('/', 1)[-1])}"
            f"<span class='time'>{node.running_s:.2f} s</span>{recovered}"
            f"{f'<ul>{inner}</ul>' if inner else ''}</li>"
        )

    return f"<h2>tree</h2><ul class='tree' id='tree'>{''.join(item(path) for path in roots)}</ul>"


def _figure(name: str, figure) -> str:
    """A plotly figure under its heading; a string says why there is none."""
    if figure is None:
        return ""
    if isinstance(figure, str):
        return f"<h2>{html.escape(name)}</h2><p class='missing'>{html.escape(figure)}</p>"
    body = figure.to_html(full_html=False, include_plotlyjs=False, div_id=f"plot-{name}")
    return f"<h2>{html.escape(name)}</h2>{body}"


def _timeline(run: Run, nodes: dict[str, NodeRecord]):
    """When each leaf ran (bars, coloured by how it ended), faults and recoveries marked."""
    import plotly.graph_objects as go

    parents = {path.rsplit("/", 1)[0] for path in nodes if "/" in path}
    leaves = [node for path, node in nodes.items() if path not in parents and node.intervals]
    figure = go.Figure()
    for status, colour in STATUS_COLOURS.items():
        spans = [(node.path, start, end) for node in leaves for start, end, ended in node.intervals if ended == status]
        if spans:
            figure.add_bar(
                y=[path for path, _, _ in spans],
                x=[max(end - start, 0.01) for _, start, end in spans],
                base=[start for _, start, _ in spans],
                orientation="h",
                name=status,
                marker_color=colour,
            )
    for kind, symbol in (("fault", "x"), ("recovery", "diamond")):
        marks = [e for e in run.events if e["event"] == kind]
        if marks:
            figure.add_scatter(
                x=[e["t"] for e in marks],
                y=[e.get("node") or e.get("driver") or kind for e in marks],
                mode="markers",
                marker={"symbol": symbol, "size": 11, "color": "#6a1b9a" if kind == "recovery" else "black"},
                name=kind,
                text=[e.get("kind", "") for e in marks],
            )
    paths = [node.path for node in leaves]
    figure.update_yaxes(tickvals=paths, ticktext=[_short(path) for path in paths])
    figure.update_layout(barmode="overlay", xaxis_title="s", height=max(300, 22 * len(leaves) + 120))
    return figure


def _short(path: str) -> str:
    """A node's name with its parent's: enough to tell the timeline's rows apart."""
    return "/".join(path.split("/")[-2:])


def _workflow_figures(run: Run) -> list[tuple[str, Any]]:
    """The pictures this run has the data for; one its data cannot draw (a journal edited by
    hand) is named with why, in place of the picture."""
    makers = [
        ("force along and across the pen, stroke by stroke", lambda: _stroke_force(run)),
        ("force on the wrist", lambda: _force(run)),
        ("the tool's path and the last capture", lambda: _scene_3d(run)),
        ("springback per bend", lambda: _springback(run)),
        ("predicted gain of each decision", lambda: _decisions(run)),
    ]
    makers += [
        (str(e.get("title", "geometry")), lambda e=e: _geometry(e)) for e in run.events if e["event"] == "geometry"
    ]
    makers.append(("step by step", lambda: _series(run)))
    figures = []
    for name, make in makers:
        try:
            made = make()
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            figures.append((name, f"cannot draw it from this run's data: {type(exc).__name__}: {exc}"))
            continue
        if isinstance(made, list):
            figures += [(f"{series} step by step", figure) for series, figure in made]
        elif made is not None:
            figures.append((name, made))
    return figures


def _figures(run: Run, name: str) -> list[Any]:
    """The values a run added to list figure ``name``, in order (its ``figure`` events)."""
    return [e.get("value") for e in run.events if e["event"] == "figure" and e.get("name") == name]


def _stroke_force(run: Run):
    """A drawing's force along the pen and across it over each stroke (thesis Fig. 3.21), the
    commanded force and the slippages that stopped a stroke marked."""
    import numpy as np
    import plotly.graph_objects as go
    from plotly.colors import DEFAULT_PLOTLY_COLORS

    strokes = [e for e in run.events if e["event"] == "stroke_force" and e.get("sensor_t")]
    if not strokes:
        return None
    figure = go.Figure()
    for number, stroke in enumerate(strokes):
        colour = DEFAULT_PLOTLY_COLORS[stroke.get("stroke", number) % len(DEFAULT_PLOTLY_COLORS)]
        label = f"stroke {stroke.get('stroke')} ({stroke.get('pen')})"
        for key, dash, side in (("along_n", "solid", "along"), ("across_n", "dot", "across")):
            figure.add_scatter(
                x=np.asarray(stroke["sensor_t"], dtype=float),
                y=np.asarray(stroke.get(key, []), dtype=float),
                mode="lines",
                line={"color": colour, "dash": dash},
                name=f"{label}, {side}",
                legendgroup=label,
            )
    commanded = [s for s in strokes if s.get("commanded_n")]
    if commanded:
        figure.add_scatter(
            x=[x for s in commanded for x in (s["sensor_t"][0], s["sensor_t"][-1], None)],
            y=[y for s in commanded for y in (s["commanded_n"], s["commanded_n"], None)],
            mode="lines",
            line={"color": "#555", "dash": "dash", "width": 1},
            name="commanded",
        )
    slips = [s for s in strokes if s.get("slip") and s["slip"].get("sensor_t") is not None]
    if slips:
        figure.add_scatter(
            x=[s["slip"]["sensor_t"] for s in slips],
            y=[s["along_n"][-1] if s.get("along_n") else 0.0 for s in slips],
            mode="markers",
            marker={"symbol": "x", "size": 12, "color": "black"},
            name="slippage",
            text=[f"{s['slip'].get('kind')} at point {s['slip'].get('point')}" for s in slips],
        )
    figure.update_layout(xaxis_title="s (the sensor's clock)", yaxis_title="N")
    return figure


def _force(run: Run):
    """The F/T sensor's force over the run (along the sensor's z and across it), recoveries marked."""
    import numpy as np
    import plotly.graph_objects as go

    states = [m for m in run.channels.get("shokunin/sim/ft/state", []) if "force" in m and "t" in m]
    if not states:
        return None
    t = np.array([m["t"] for m in states], dtype=float)
    force = np.array([m["force"] for m in states], dtype=float)
    figure = go.Figure()
    figure.add_scatter(x=t, y=force[:, 2], name="along the sensor's z, N", mode="lines")
    figure.add_scatter(x=t, y=np.hypot(force[:, 0], force[:, 1]), name="across it (x, y), N", mode="lines")
    recoveries = [e for e in run.events if e["event"] == "recovery"]
    if recoveries:  # the journal's clock and the sensor's start together in a simulated run
        figure.add_scatter(
            x=[e["t"] for e in recoveries],
            y=[0.0] * len(recoveries),
            mode="markers",
            marker={"symbol": "diamond", "size": 11, "color": "#6a1b9a"},
            name="recovery",
            text=[e.get("kind", "") for e in recoveries],
        )
    figure.update_layout(xaxis_title="s", yaxis_title="N")
    return figure


def _scene_3d(run: Run):
    """The tool's path (from its poses) and the last capture's points, in the world."""
    import base64

    import numpy as np
    import plotly.graph_objects as go
    from scipy.spatial.transform import Rotation

    poses = run.channels.get("/arm/tcp", [])
    clouds = run.channels.get("/camera/points", [])
    if not poses and not clouds:
        return None
    figure = go.Figure()
    if clouds:
        cloud = clouds[-1]
        points = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3).astype(float)
        points = points[:: max(1, len(points) // MAX_CLOUD_POINTS)]
        position, orientation = cloud["pose"]["position"], cloud["pose"]["orientation"]
        world = Rotation.from_quat([orientation[a] for a in "xyzw"]).apply(points) + [position[a] for a in "xyz"]
        figure.add_scatter3d(
            x=world[:, 0], y=world[:, 1], z=world[:, 2], mode="markers", marker={"size": 1}, name="last capture"
        )
    if poses:
        path = np.array([[p["pose"]["position"][a] for a in "xyz"] for p in poses])
        figure.add_scatter3d(x=path[:, 0], y=path[:, 1], z=path[:, 2], mode="lines", name="tool")
    figure.update_layout(scene={"aspectmode": "data"}, height=600)
    return figure


def _geometry(event: dict[str, Any]):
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


def _springback(run: Run):
    """A bend run's springback: commanded, measured (× where skipped) and true (sim) per bend."""
    import plotly.graph_objects as go

    rows = [row for row in _figures(run, "bends_made") if isinstance(row, dict)] or run.result.get("bends_made")
    if not rows:
        return None
    labels = [f"bend {row['bend']}" for row in rows]
    figure = go.Figure()
    figure.add_bar(x=labels, y=[row.get("springback_deg") for row in rows], name="measured springback, °")
    figure.add_bar(x=labels, y=[row.get("true_springback_deg") for row in rows], name="true springback (sim), °")
    figure.add_scatter(
        x=labels, y=[row.get("commanded_deg") for row in rows], name="commanded, °", mode="markers", yaxis="y2"
    )
    skipped = [label for label, row in zip(labels, rows, strict=True) if row.get("springback_deg") is None]
    if skipped:
        figure.add_scatter(x=skipped, y=[0.0] * len(skipped), mode="markers", marker={"symbol": "x"}, name="skipped")
    figure.update_layout(barmode="group", yaxis={"title": "springback, °"}, yaxis2={"overlaying": "y", "side": "right"})
    return figure


def _decisions(run: Run):
    """A scan's decisions: the gain each predicted for the view it chose, beside the coverage
    (sim) that view's capture reached."""
    import plotly.graph_objects as go

    decisions = [e for e in run.events if e["event"] == "decision" and e.get("gain") is not None]
    if not decisions:
        return None
    steps = list(range(1, len(decisions) + 1))
    figure = go.Figure()
    figure.add_bar(x=steps, y=[e["gain"] for e in decisions], name="predicted gain",
                   text=[e.get("method", "") for e in decisions])  # fmt: skip
    coverage = [v for v in _figures(run, "coverage") if isinstance(v, (int, float))]
    if len(coverage) > 1:  # the first capture is before any decision
        figure.add_scatter(x=steps, y=coverage[1 : len(steps) + 1], name="coverage after it (sim)",
                           mode="lines+markers", yaxis="y2")  # fmt: skip
    figure.update_layout(
        xaxis_title="decision", yaxis={"title": "predicted gain"},
        yaxis2={"title": "coverage", "overlaying": "y", "side": "right", "range": [0, 1]},
    )  # fmt: skip
    return figure


def _series(run: Run) -> list[tuple[str, Any]]:
    """Each number the run added to step by step (a scan's coverage per view, a bend's drag
    fed), from its ``figure`` events."""
    import plotly.graph_objects as go

    series: dict[str, list[float]] = {}
    for event in run.events:
        value = event.get("value")
        if event["event"] == "figure" and isinstance(value, (int, float)) and not isinstance(value, bool):
            series.setdefault(event.get("name", "figure"), []).append(value)
    out = []
    for name, values in series.items():
        if len(values) > 1:
            figure = go.Figure(go.Scatter(x=list(range(1, len(values) + 1)), y=values, mode="lines+markers", name=name))
            figure.update_layout(xaxis_title="step", yaxis_title=name, height=320)
            out.append((name, figure))
    return out
