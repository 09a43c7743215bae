"""Strokes in: a JSON stroke format, SVG paths and Hershey vector text, resampled and fitted.

A drawing is a list of strokes, each a polyline in the drawing plane (metres inside, x right,
y up) drawn with one pen. The JSON format (lengths in ``units``, mm by default)::

    {"units": "mm", "strokes": [{"pen": "black", "points": [[0, 0], [10, 0], [10, 10]]}]}

An SVG is drawn as a viewer shows it: its visible stroked shapes, at the size its width, height
and viewBox give. Bad input raises :class:`StrokeError` naming the file and the stroke or point,
never quoting a file that is not what it claims to be.
"""

from __future__ import annotations

import io
import json
import math
import re
import reprlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

UNITS = {"m": 1.0, "mm": 0.001}
PX = 0.0254 / 96  # m: the CSS pixel, an SVG's user unit when it gives no other
NATIVE = "native"  # a size: the drawing keeps its own
MAX_POINTS = 1_000_000
MAX_STROKES = 2_000  # a drawing of more is a mistake (or a picture): it would take days to draw
MAX_NUMBERS = 100_000  # coordinates in an SVG's shapes: reading and sampling them takes 2 s or so at most
MAX_BYTES = 5_000_000  # a stroke file larger than this is not a drawing (and would take long to read)
MAX_TEXT = 500  # characters of text:WORDS
MAX_EXTENT = 10.0  # m: a drawing larger than this is a mistake of units
SHAPES = ("path", "rect", "circle", "ellipse", "line", "polyline", "polygon")  # SVG elements that draw
UNDRAWN = ("symbol", "marker", "mask")  # SVG containers drawn only where referenced (markers, masks: not at all)
XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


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
    data = read_bounded(path)
    if path.suffix.lower() == ".svg":
        return svg_strokes(path, data=data)
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise StrokeError(f"{path}: cannot read strokes: not JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:  # its position only: the text may be anything
        raise StrokeError(f"{path}: cannot read strokes: not JSON ({exc.msg}, line {exc.lineno})") from None
    except (ValueError, RecursionError):
        raise StrokeError(f"{path}: cannot read strokes: not JSON") from None
    return strokes_from_json(doc, str(path))


def read_bounded(path: Path) -> bytes:
    """The file's bytes, at most :data:`MAX_BYTES`; StrokeError naming the file and only why not."""
    try:
        with path.open("rb") as file:
            data = file.read(MAX_BYTES + 1)
    except OSError as exc:
        raise StrokeError(f"{path}: cannot read strokes: {exc.strerror or type(exc).__name__}") from None
    if len(data) > MAX_BYTES:
        raise StrokeError(f"{path}: over {MAX_BYTES / 1e6:g} MB, too large for a stroke file")
    return data


def strokes_from_json(doc, where: str) -> list[Stroke]:
    if not isinstance(doc, dict) or not isinstance(doc.get("strokes"), list):
        raise StrokeError(f"{where}: expected an object with a list 'strokes'")
    units = doc.get("units", "mm")
    if not isinstance(units, str) or units not in UNITS:
        raise StrokeError(f"{where}: units must be m or mm, got {reprlib.repr(units)}")
    if len(doc["strokes"]) > MAX_STROKES:
        raise StrokeError(f"{where}: {len(doc['strokes'])} strokes (at most {MAX_STROKES})")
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
            raise StrokeError(f"{where}: stroke {index} pen must be a name, got {reprlib.repr(pen)}")
        strokes.append(Stroke(points, pen))
    return check(strokes, where)


def svg_strokes(
    path: str | Path, step: float = 0.0005, pen: str | None = None, data: bytes | None = None
) -> list[Stroke]:
    """What a viewer draws of an SVG file as strokes: its visible stroked shapes (a filled shape
    without a stroke has no outline to draw; text, images, markers and hidden shapes are not
    drawn), at their physical size (width, height and viewBox; a unitless length is a CSS pixel,
    1/96 in), curves sampled every ``step`` (m); y down in the file and up in the drawing. The
    pen is the shape's stroke colour, ``#rrggbb`` (``pen`` overrides). The elements are counted
    (each ``use`` expanded) before any is built, so a huge file is refused quickly."""
    import svgelements

    path = Path(path)
    if not (math.isfinite(step) and step > 0):
        raise StrokeError(f"{path}: the sampling step must be a positive length, got {step!r}")
    root = svg_tree(path, read_bounded(path) if data is None else data)
    try:
        svg = svgelements.SVG.parse(io.BytesIO(ET.tostring(root)), ppi=96.0)
    except Exception:  # noqa: BLE001 - any parse failure is bad input; its text may quote the file
        raise StrokeError(f"{path}: cannot read SVG: svgelements cannot parse it") from None
    subpaths = []  # (pen, [(segment, its length in px)]) per subpath
    for element in visible_strokes(svg):
        for sub in svgelements.Path(element).as_subpaths():
            drawn = [s for s in svgelements.Path(sub) if isinstance(s, svgelements.Linear | svgelements.Curve)]
            segments = [(s, rough_length(s)) for s in drawn]  # not its moves
            if sum(length for _, length in segments) > 0:
                subpaths.append((pen or element.stroke.hexrgb, segments))
    if not subpaths:
        raise StrokeError(
            f"{path}: no visible stroked shapes to draw (a shape is drawn where it has a stroke; "
            "fills, text, images and hidden shapes are not)"
        )
    points = sum(math.ceil(sum(length for _, length in segments) * PX / step) + 1 for _, segments in subpaths)
    if len(subpaths) > MAX_STROKES or points > MAX_POINTS:
        raise StrokeError(
            f"{path}: {len(subpaths)} strokes of {points} points at {step * 1e3:g} mm "
            f"(at most {MAX_STROKES} strokes and {MAX_POINTS} points)"
        )
    strokes = []
    for colour, segments in subpaths:
        pieces = [np.asarray(s.npoint(np.linspace(0.0, 1.0, samples(s, length * PX, step)))) for s, length in segments]
        sampled = np.vstack(pieces) * [PX, -PX]  # px, y down -> m, y up
        strokes.append(resample(Stroke(sampled, colour), step))  # then evenly along the length
    return check(strokes, str(path))


def svg_tree(path: Path, data: bytes) -> ET.Element:
    """The file's XML if it is an SVG of at most :data:`MAX_STROKES` shapes and subpaths and
    :data:`MAX_NUMBERS` coordinates (each ``use`` counted as what it repeats), its symbols,
    markers and masks moved into a ``defs`` (drawn only where a ``use`` places a symbol);
    StrokeError saying what it is not."""
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:  # its position only: the text may be anything
        line, column = exc.position
        raise StrokeError(f"{path}: cannot read SVG: not well-formed XML (line {line}, column {column})") from None
    except (ValueError, RecursionError):
        raise StrokeError(f"{path}: cannot read SVG: not well-formed XML") from None
    if local(root.tag) != "svg":
        raise StrokeError(f"{path}: cannot read SVG: its root element is not <svg>")
    ids = {element.get("id"): element for element in root.iter() if element.get("id")}
    counted: dict[int, tuple[int, int]] = {}

    def count(element: ET.Element, within: frozenset) -> tuple[int, int]:
        """The shapes and subpaths, and the numbers in their geometry, under ``element``."""
        if id(element) in within:
            raise StrokeError(f"{path}: cannot read SVG: a <use> repeats an element that holds it")
        if id(element) not in counted:
            tag, data = local(element.tag), element.get("d", "")
            shapes = (data.count("M") + data.count("m") or 1) if tag in SHAPES else 0
            numbers = (len(NUMBER.findall(data or element.get("points", ""))) or 4) if tag in SHAPES else 0
            href = (element.get("href") or element.get(XLINK_HREF) or "") if tag == "use" else ""
            inner = within | {id(element)}
            below = [count(child, inner) for child in element]
            if href.startswith("#") and href[1:] in ids:
                below.append(count(ids[href[1:]], inner))
            counted[id(element)] = (shapes + sum(b[0] for b in below), numbers + sum(b[1] for b in below))
        return counted[id(element)]

    try:
        shapes, numbers = count(root, frozenset())
    except RecursionError:
        raise StrokeError(f"{path}: cannot read SVG: its elements are nested too deeply") from None
    if shapes > MAX_STROKES or numbers > MAX_NUMBERS:
        raise StrokeError(
            f"{path}: {shapes} shapes and subpaths of {numbers} coordinates "
            f"(at most {MAX_STROKES} strokes and {MAX_NUMBERS} coordinates)"
        )
    parents = {child: parent for parent in root.iter() for child in parent}
    undrawn = [element for element in root.iter() if local(element.tag) in UNDRAWN]
    if undrawn:
        defs = ET.SubElement(root, "{http://www.w3.org/2000/svg}defs")
        for element in undrawn:
            if local(parents[element].tag) not in UNDRAWN:  # nested ones move with their container
                parents[element].remove(element)
                defs.append(element)
    return root


def visible_strokes(node, hidden: bool = False):
    """The shapes under an svgelements node that a viewer strokes, in document order: with a
    stroke of some colour, opacity and width, not hidden (``display: none`` svgelements drops;
    ``visibility`` is inherited, and so in each shape's values; ``opacity: 0`` hides everything
    under it, whatever that sets)."""
    import svgelements

    for child in node:
        values = getattr(child, "values", None) or {}
        gone = hidden or opacity(values.get("opacity")) == 0.0
        if isinstance(child, svgelements.Shape):
            stroke = child.stroke
            drawn = stroke is not None and stroke.value is not None and stroke.alpha > 0
            width = child.stroke_width if child.stroke_width is not None else 1.0
            visible = str(values.get("visibility", "visible")).strip() not in ("hidden", "collapse")
            if not gone and drawn and width > 0 and visible:
                yield child
        elif isinstance(child, list):  # a group, a use
            yield from visible_strokes(child, gone)


def samples(segment, length: float, step: float) -> int:
    """How many points sample a segment ``length`` long (m) at ``step``: a line's ends; a curve
    16 a step by its parameter (uneven along its length), to be resampled evenly."""
    import svgelements

    return 2 if isinstance(segment, svgelements.Linear) else 16 * max(1, math.ceil(length / step)) + 1


def rough_length(segment) -> float:
    """A line's or a curve's length (its units), to size its sampling: a curve's by 16 chords,
    cheap where the exact one integrates."""
    import svgelements

    if isinstance(segment, svgelements.Linear):
        return float(segment.length())
    rough = np.asarray(segment.npoint(np.linspace(0.0, 1.0, 17)), dtype=float)
    return float(np.linalg.norm(np.diff(rough, axis=0), axis=1).sum())


def opacity(value) -> float:
    """An SVG opacity (a number or a percentage) clipped to [0, 1]; 1 when unset or unreadable."""
    text = str(value if value is not None else "1").strip()
    try:
        number = float(text[:-1]) / 100 if text.endswith("%") else float(text)
    except ValueError:
        return 1.0
    return min(max(number, 0.0), 1.0) if math.isfinite(number) else 1.0


def local(tag) -> str:
    """An XML tag without its namespace (comments and the like: empty)."""
    return tag.rpartition("}")[2] if isinstance(tag, str) else ""


def text_strokes(text: str, height: float = 0.02, pens: list[str] | None = None, font: str = "futural") -> list[Stroke]:
    """``text`` set in a Hershey vector font, ``height`` tall (m); letter i drawn with
    ``pens[i % len(pens)]`` (all black by default)."""
    from HersheyFonts import HersheyFonts

    if not text.strip():
        raise StrokeError("text: nothing to draw")
    if len(text) > MAX_TEXT:
        raise StrokeError(f"text: {len(text)} characters (at most {MAX_TEXT})")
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
    return check(strokes, f"text {reprlib.repr(text)}")


def resample(stroke: Stroke, step: float) -> Stroke:
    """The stroke with points every ``step`` (m) along its length (its ends kept)."""
    if step <= 0:
        raise StrokeError(f"resample: step must be positive, got {step}")
    lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(stroke.points, axis=0), axis=1))])
    stations = np.linspace(0.0, lengths[-1], max(2, int(np.ceil(lengths[-1] / step - 1e-9)) + 1))
    points = np.column_stack([np.interp(stations, lengths, stroke.points[:, i]) for i in range(2)])
    return replace(stroke, points=points)


def fit(strokes: list[Stroke], width: float | str, height: float | str) -> list[Stroke]:
    """The drawing scaled uniformly to fit a ``width`` × ``height`` region, centred on the origin;
    either :data:`NATIVE`: centred at its own size."""
    every = np.vstack([s.points for s in check(strokes)])
    low, high = every.min(axis=0), every.max(axis=0)
    size = np.maximum(high - low, 1e-12)
    scale = 1.0 if NATIVE in (width, height) else min(width / size[0], height / size[1])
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
