"""A run as one self-contained web page (``shokunin report RUN -o report.html``), from its MCAP
recording (shokunin.recording) or its journal: what it ran, how it ended, the tree with each
node's last status and time spent, a timeline with the faults and recoveries, and then the
pictures the workflows' panels draw where the run has their data (:mod:`shokunin.report_panels`:
the force along the pen over each stroke, the goal against the true trace, the bent wire and the
scan's mesh in 3D, the springback of each bend, each decision's predicted gain, the tool's path
and the last capture, the figures that grow step by step; a plug-in's own). The page is the
template ``shokunin/templates/report.html`` (jinja2, every value escaped). Plots are plotly's,
its script inlined: the page needs no network.
"""

from __future__ import annotations

import json
import platform
import re
from dataclasses import dataclass, field
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

from markupsafe import Markup

from shokunin.runtime.journal import short_path

STATUS_COLOURS = {
    "SUCCESS": "#2e7d32",
    "FAILURE": "#c62828",
    "RUNNING": "#f9a825",
    "INVALID": "#757575",
    "SKIPPED": "#90a4ae",
}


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
        from shokunin.report_panels import panels

        run = Run(events=[])
        drawn = {channel for entry in panels() for channel in entry.channels}  # the bus channels the panels read
        for topic, message, _ in read_messages(path, {JOURNAL, *drawn}):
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
    """The report's page: the run, the tree, the timeline, then each panel's sections
    (:mod:`shokunin.report_panels`), from the template ``templates/report.html``."""
    from plotly.offline import get_plotlyjs

    nodes = node_records(run)
    sections = [_section("timeline", _timeline(run, nodes))]
    sections += [_section(title, figure) for title, figure in _panel_figures(run)]
    return (
        _templates()
        .get_template("report.html")
        .render(
            title=f"shokunin report: {run.start.get('tree', 'run')}",
            plotly_js=Markup(get_plotlyjs()),
            header=_header(run),
            tree=_tree(nodes),
            sections=sections,
        )
        + "\n"
    )


@cache
def _templates():
    """The report's templates (shokunin/templates), every value escaped unless marked safe."""
    from jinja2 import Environment, PackageLoader, StrictUndefined

    return Environment(loader=PackageLoader("shokunin", "templates"), autoescape=True, undefined=StrictUndefined)


def _header(run: Run) -> list[tuple[str, str]]:
    """The run's table: what it ran, with what, how it ended, and the result's figures."""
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
    return [(str(k), _text(v)) for k, v in rows if v is not None]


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


def _tree(nodes: dict[str, NodeRecord]) -> list[dict[str, Any]]:
    """The nodes nested under their paths' parents, each with its last status, time spent
    RUNNING and recoveries: the template's tree."""
    children: dict[str, list[str]] = {}
    roots = []
    for path in nodes:
        parent = path.rsplit("/", 1)[0] if "/" in path else None
        while parent is not None and parent not in nodes:  # a parent the journal never named
            parent = parent.rsplit("/", 1)[0] if "/" in parent else None
        (children.setdefault(parent, []) if parent is not None else roots).append(path)

    def item(path: str) -> dict[str, Any]:
        node = nodes[path]
        return {
            "path": path,
            "name": path.rsplit("/", 1)[-1],
            "status": node.status,
            "colour": STATUS_COLOURS.get(node.status, "#757575"),
            "running_s": node.running_s,
            "recoveries": node.recoveries,
            "children": [item(child) for child in children.get(path, [])],
        }

    return [item(path) for path in roots]


def _section(title: str, figure: Any) -> dict[str, Any]:
    """A plotly figure under its heading; a string says why there is none."""
    if isinstance(figure, str):
        return {"title": title, "missing": figure, "body": None}
    div_id = "plot-" + re.sub(r'["<>&\\\x00-\x1f\x7f]', "_", title)  # plotly writes it into HTML and JS as it is
    body = figure.to_html(full_html=False, include_plotlyjs=False, div_id=div_id)
    return {"title": title, "missing": None, "body": Markup(body)}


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
    figure.update_yaxes(tickvals=paths, ticktext=[short_path(path) for path in paths])
    figure.update_layout(barmode="overlay", xaxis_title="s", height=max(300, 22 * len(leaves) + 120))
    return figure


def _panel_figures(run: Run) -> list[tuple[str, Any]]:
    """The sections the registered panels draw from this run, in their order: (title, figure),
    or (title, why there is none) for a panel whose data it cannot draw (a journal edited by
    hand)."""
    from shokunin.report_panels import DATA_ERRORS, cannot_draw, panels

    figures = []
    for entry in panels():
        try:
            made = entry.draw(run)
        except DATA_ERRORS as exc:
            figures.append((entry.title, cannot_draw(exc)))
            continue
        if isinstance(made, list):
            figures += [(str(title), figure) for title, figure in made if figure is not None]
        elif made is not None:
            figures.append((entry.title, made))
    return figures
