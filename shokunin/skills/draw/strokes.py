"""Strokes in: a JSON stroke format, SVG paths and Hershey vector text, resampled and fitted.

A drawing is a list of strokes, each a polyline in the drawing plane (metres inside, x right,
y up) drawn with one pen. The JSON format (lengths in ``units``, mm by default)::

    {"units": "mm", "strokes": [{"pen": "black", "points": [[0, 0], [10, 0], [10, 10]]}]}

Bad input raises :class:`StrokeError` naming the file and the stroke or point.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

UNITS = {"m": 1.0, "mm": 0.001}
MAX_POINTS = 1_000_000
MAX_EXTENT = 10.0  # m: a drawing larger than this is a mistake of units


class StrokeError(ValueError):
    """Strokes that cannot be drawn: empty, non-finite, oversized or malformed; says where."""


@dataclass(frozen=True)
class Stroke:
    points: np.ndarray  # n × 2, m
    pen: str = "black"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def check(strokes: list[Stroke], where: str = "strokes") -> list[Stroke]:
    """The strokes if they can be drawn; StrokeError naming the first that cannot."""
    if not strokes:
        raise StrokeError(f"{where}: no strokes")
    total = 0
    for index, stroke in enumerate(strokes):
        points = stroke.points
        if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
            raise StrokeError(f"{where}: stroke {index} needs at least 2 points of [x, y], got shape {points.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(points), axis=1))
        if len(bad):
            raise StrokeError(f"{where}: stroke {index} point {bad[0]} is not finite: {points[bad[0]].tolist()}")
        if stroke.length == 0.0:
            raise StrokeError(f"{where}: stroke {index} has no length (all its points coincide)")
        total += len(points)
    every = np.vstack([s.points for s in strokes])
    extent = float(np.max(every.max(axis=0) - every.min(axis=0)))
    if extent > MAX_EXTENT or total > MAX_POINTS:
        raise StrokeError(
            f"{where}: the drawing is {extent:.3g} m across with {total} points "
            f"(at most {MAX_EXTENT:g} m and {MAX_POINTS} points; are the units right?)"
        )
    return strokes


def load_strokes(path: str | Path) -> list[Stroke]:
    """Strokes from a JSON stroke file, an SVG file (by its suffix), checked."""
    path = Path(path)
    if path.suffix.lower() == ".svg":
        return svg_strokes(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise StrokeError(f"{path}: cannot read strokes: {exc}") from None
    return strokes_from_json(doc, str(path))


def strokes_from_json(doc, where: str) -> list[Stroke]:
    if not isinstance(doc, dict) or not isinstance(doc.get("strokes"), list):
        raise StrokeError(f"{where}: expected an object with a list 'strokes'")
    units = doc.get("units", "mm")
    if units not in UNITS:
        raise StrokeError(f"{where}: units must be m or mm, got {units!r}")
    strokes = []
    for index, entry in enumerate(doc["strokes"]):
        if not isinstance(entry, dict) or "points" not in entry:
            raise StrokeError(f"{where}: stroke {index} must be an object with 'points' (and 'pen')")
        try:
            points = np.array(entry["points"], dtype=float) * UNITS[units]
        except (TypeError, ValueError):
            raise StrokeError(f"{where}: stroke {index} points must be [x, y] numbers") from None
        pen = entry.get("pen", "black")
        if not isinstance(pen, str) or not pen:
            raise StrokeError(f"{where}: stroke {index} pen must be a name, got {pen!r}")
        strokes.append(Stroke(points, pen))
    return check(strokes, where)


def svg_strokes(path: str | Path, step: float = 0.0005, pen: str | None = None) -> list[Stroke]:
    """The paths of an SVG file as strokes, curves sampled every ``step`` (m); the pen is the
    path's stroke colour (``pen`` overrides). Lengths come out in millimetres (a unitless SVG is
    taken as millimetres), y down in the file and up in the drawing."""
    import svgelements

    try:
        svg = svgelements.SVG.parse(str(path), ppi=25.4)  # 1 px = 1 mm: physical sizes come out in mm
    except Exception as exc:  # noqa: BLE001 - any parse failure is bad input
        raise StrokeError(f"{path}: cannot read SVG: {exc}") from None
    strokes = []
    for element in svg.elements():
        if not isinstance(element, svgelements.Shape):
            continue
        colour = pen or (
            str(element.stroke) if element.stroke is not None and element.stroke.value is not None else "black"
        )
        for sub in svgelements.Path(element).as_subpaths():
            sub = svgelements.Path(sub)
            length = sub.length() * 0.001
            if length <= 0:
                continue
            dense = np.linspace(0.0, 1.0, 16 * max(2, int(np.ceil(length / step))) + 1)  # by the curve parameter
            points = np.asarray(sub.npoint(dense), dtype=float) * [0.001, -0.001]  # mm, y down -> m, y up
            strokes.append(resample(Stroke(points, colour), step))  # then evenly along the length
    return check(strokes, str(path))


def text_strokes(text: str, height: float = 0.02, pens: list[str] | None = None, font: str = "futural") -> list[Stroke]:
    """``text`` set in a Hershey vector font, ``height`` tall (m); letter i drawn with
    ``pens[i % len(pens)]`` (all black by default)."""
    from HersheyFonts import HersheyFonts

    if not text.strip():
        raise StrokeError("text: nothing to draw")
    hershey = HersheyFonts()
    hershey.load_default_font(font)
    hershey.normalize_rendering(height * 1000.0)
    strokes, drawn = [], 0
    pens = pens or ["black"]
    letter = 0
    for index, char in enumerate(text):
        rendered = [np.array(s, dtype=float) * 0.001 for s in hershey.strokes_for_text(text[: index + 1])]
        new = rendered[drawn:]  # rendering a prefix is deterministic: the new strokes are this letter's
        drawn = len(rendered)
        strokes += [Stroke(points, pens[letter % len(pens)]) for points in new if len(points) >= 2]
        letter += bool(new) and not char.isspace()
    return check(strokes, f"text {text!r}")


def resample(stroke: Stroke, step: float) -> Stroke:
    """The stroke with points every ``step`` (m) along its length (its ends kept)."""
    if step <= 0:
        raise StrokeError(f"resample: step must be positive, got {step}")
    lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(stroke.points, axis=0), axis=1))])
    stations = np.linspace(0.0, lengths[-1], max(2, int(np.ceil(lengths[-1] / step - 1e-9)) + 1))
    points = np.column_stack([np.interp(stations, lengths, stroke.points[:, i]) for i in range(2)])
    return replace(stroke, points=points)


def fit(strokes: list[Stroke], width: float, height: float) -> list[Stroke]:
    """The drawing scaled uniformly to fit a ``width`` × ``height`` region, centred on the origin."""
    every = np.vstack([s.points for s in check(strokes)])
    low, high = every.min(axis=0), every.max(axis=0)
    size = np.maximum(high - low, 1e-12)
    scale = min(width / size[0], height / size[1])
    centre = (low + high) / 2
    return [replace(s, points=(s.points - centre) * scale) for s in strokes]


def lattice(size: float = 0.08, lines: int = 9, points: int = 81) -> list[Stroke]:
    """The lattice of Table 3.2: ``lines`` strokes along x and as many along y over a ``size``
    square centred on the origin, ``points`` points each (18 × 81 on 80 mm; 14 × 61 on 60 mm)."""
    ticks = np.linspace(-size / 2, size / 2, lines)
    along = np.linspace(-size / 2, size / 2, points)
    rows = [Stroke(np.column_stack([along, np.full(points, y)])) for y in ticks]
    columns = [Stroke(np.column_stack([np.full(points, x), along])) for x in ticks]
    return rows + columns
