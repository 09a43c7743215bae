"""The report's pictures, as panels: each workflow says what it can draw from a run, and the
report (:mod:`shokunin.report`) lays out what they drew.

A panel is a function of the run (:class:`shokunin.report.Run`: the journal's ``events``, a
recording's bus ``channels``, its ``metadata``) registered under a title::

    from shokunin.report_panels import panel

    @panel("pen lifts per stroke", order=15)
    def lifts(run):
        lifts = [e for e in run.events if e["event"] == "pen_lift"]
        if not lifts:
            return None  # nothing of this run's to draw: no section
        import plotly.graph_objects as go
        return go.Figure(go.Bar(y=[e["count"] for e in lifts]))

It returns None (the run has no data for it: the page has no such section), a figure (plotly's,
or anything with its ``to_html``) shown under the title, a string saying why there is no
figure, or a list of ``(title, figure or string)`` for a panel that makes several sections (one
per ``geometry`` event). A panel whose data is not what it expects (KeyError, TypeError,
ValueError, IndexError: a journal edited by hand) gets its title and why in place of the
picture; the rest of the page is made all the same. ``order`` places the sections (shokunin's
own take 10 to 70; a plug-in's come after them unless it says otherwise); ``channels`` names the
bus channels the panel reads from a recording (``run.channels``), which the report then loads.

shokunin's panels are registered by :mod:`.draw`, :mod:`.scan`, :mod:`.bend` (a workflow's own
events), :mod:`.recording` (a recording's channels) and :mod:`.journal` (what every workflow
journals); a plug-in's module registers its own the same way, imported from the entry point group
``shokunin.report_panels`` (docs/seeing-runs.md). A panel registered under a title already taken
replaces it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from shokunin.report import Run

ENTRY_POINT_GROUP = "shokunin.report_panels"
BUILT_IN = ("draw", "recording", "bend", "scan", "journal")  # shokunin.report_panels.<name>
DATA_ERRORS = (KeyError, TypeError, ValueError, IndexError)  # what a panel raises on data it cannot draw
PLUG_IN_ORDER = 100.0


@dataclass(frozen=True)
class Panel:
    """A picture of the report: ``draw(run)`` → None, a figure, a string (why none) or a list
    of (title, figure or string); its sections placed by ``order``; ``channels`` the recording's
    bus channels it reads."""

    title: str
    draw: Callable[[Run], Any]
    order: float = PLUG_IN_ORDER
    channels: tuple[str, ...] = ()


_registry: dict[str, Panel] = {}
_built_ins_loaded = _plug_ins_loaded = False


def register(entry: Panel) -> Panel:
    """Put ``entry`` on the report (replacing a panel of the same title: shokunin's are
    registered first)."""
    _load_built_ins()
    _registry[entry.title] = entry
    return entry


def unregister(title: str) -> None:
    """Take the panel of ``title`` off the report (nothing happens if there is none)."""
    _registry.pop(title, None)


def panel(title: str, *, order: float = PLUG_IN_ORDER, channels: tuple[str, ...] = ()):
    """Register the decorated function ``draw(run)`` as the panel ``title``; the function is
    returned as it is."""

    def decorate(draw: Callable[[Run], Any]) -> Callable[[Run], Any]:
        register(Panel(title, draw, order, tuple(channels)))
        return draw

    return decorate


def panels() -> list[Panel]:
    """Every registered panel, in order (then as registered): shokunin's and the plug-ins'
    (their modules imported on first use)."""
    global _plug_ins_loaded
    _load_built_ins()
    if not _plug_ins_loaded:
        _plug_ins_loaded = True
        for entry in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            entry.load()
    return sorted(_registry.values(), key=lambda p: p.order)


def _load_built_ins() -> None:
    global _built_ins_loaded
    if not _built_ins_loaded:
        _built_ins_loaded = True
        for name in BUILT_IN:
            importlib.import_module(f"{__name__}.{name}")


def cannot_draw(exc: Exception) -> str:
    """What a section says in place of a picture its data could not draw."""
    return f"cannot draw it from this run's data: {type(exc).__name__}: {exc}"


def figure_values(run: Run, name: str) -> list[Any]:
    """The values a run added to list figure ``name``, in order (its ``figure`` events)."""
    return [e.get("value") for e in run.events if e["event"] == "figure" and e.get("name") == name]
