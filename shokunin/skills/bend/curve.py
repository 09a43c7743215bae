"""A user's goal curve: read from its file, checked before anything moves, and where it is sharp.

A curve file holds k × 3 points in mm: ``.npy`` (one array of real numbers), or text, one point
a line (``.csv`` comma-separated, ``.txt`` whitespace-separated; ``#`` starts a comment).
:func:`read_curve` refuses, naming the file and what is wrong, a file that does not parse, a
point that is not finite, fewer than ``MIN_POINTS``, a point repeating the one before it, a
coordinate beyond ``MAX_SIZE`` from the file's origin, a curve longer than ``MAX_SIZE`` or one
that never turns. Points are counted from 0 (as in the array) and text lines from 1 (as an
editor shows them). No message quotes the file: a file that is not a curve may hold anything.
The bend tree reads a curve file when it loads, so validating it needs NumPy only.

:func:`sharp_corners` finds where a curve turns tighter than a roller can wrap a wire, which a
bending machine can only round off: what to name when a fit misses the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

MIN_POINTS = 3  # two straights and the corner between them: fewer is nothing to bend
MAX_SIZE = 10.0  # m: a curve's coordinates lie within this of its origin, and it is no longer (no cell's wire is)
MIN_GAP = 1e-6  # m: consecutive points nearer than this repeat each other
MIN_TURN = np.radians(0.5)  # rad: a curve turning less than this in all is straight (parameters.MIN_BEND)
MAX_FILE_BYTES = 64 * 2**20  # a curve file larger than this is not read
CORNER_SPAN = 1e-3  # m either side of a point: the stretch a curve's turning there is measured over


@dataclass(frozen=True)
class Corner:
    """A stretch of a curve turning tighter than a roller: the point halfway through its turn
    (the index among the curve's points, and ``at``, m along the curve from its start), how far
    the stretch turns (rad) and its tightest radius (m, the turning measured over ±``CORNER_SPAN``)."""

    index: int
    at: float
    turn: float
    radius: float


def read_curve(path: str | Path) -> np.ndarray:
    """The curve in the file at ``path`` (mm) as k × 3 points in metres; ValueError, naming the
    file and what is wrong (never what it holds), for a file that is not such a curve."""
    path = Path(path)
    name = f"shape {path}"
    if path.suffix not in (".npy", ".csv", ".txt"):
        raise ValueError(f"{name}: a curve file is .npy, .csv or .txt")
    try:
        if not path.is_file():
            raise ValueError(f"{name}: no such curve file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ValueError(f"{name}: larger than {MAX_FILE_BYTES >> 20} MiB, the most a curve file may be")
        if path.suffix == ".npy":
            points, lines = _array(path, name), None
        else:
            points, lines = _table(path.read_bytes(), "," if path.suffix == ".csv" else None, name)
    except OSError as exc:
        raise ValueError(f"{name}: cannot be read ({exc.strerror})") from None
    points = points * 1e-3
    problem = _problem(points, lines)
    if problem:
        raise ValueError(f"{name}: {problem}")
    return points


def turns(points: np.ndarray) -> np.ndarray:
    """How far (rad) a polyline turns at each of its points (0 at its ends)."""
    directions = np.diff(points, axis=0)
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-300)
    cosines = np.clip(np.einsum("ij,ij->i", directions[:-1], directions[1:]), -1.0, 1.0)
    return np.concatenate([[0.0], np.arccos(cosines), [0.0]])


def sharp_corners(points: np.ndarray, radius: float, span: float = CORNER_SPAN) -> list[Corner]:
    """The stretches of a curve (k × 3 points, m) that turn tighter than ``radius`` (m): where,
    over ``span`` m either side of a point, it turns more than the roller would along that
    length. A polyline's corner is one (its radius there is 0); a smooth curve's are where its
    radius of curvature is below ``radius``. In order along the curve."""
    points = np.asarray(points, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    turned = np.concatenate([[0.0], np.cumsum(turns(points))])  # turned[i]: the turning of points 0 … i - 1
    low, high = np.searchsorted(s, s - span, side="left"), np.searchsorted(s, s + span, side="right")
    window = np.minimum(s + span, s[-1]) - np.maximum(s - span, 0.0)
    turning = turned[high] - turned[low]
    with np.errstate(divide="ignore", invalid="ignore"):
        local = np.where(turning > 0, window / turning, np.inf)
    sharp = local < radius
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sharp.astype(int), [0]])))
    corners = []
    for first, end in zip(edges[::2], edges[1::2]):
        turn = turned[end] - turned[first]
        k = first + int(np.searchsorted(turned[first + 1 : end + 1] - turned[first], turn / 2))  # its turning's middle
        corners.append(Corner(int(k), float(s[k]), float(turn), float(local[first:end].min())))
    return corners


def describe(corners: list[Corner], most: int = 5) -> str:
    """The corners as a message names them: where (mm along the curve, and the point) and how far they turn."""
    named = [f"{c.at * 1e3:.1f} mm (point {c.index}) by {np.degrees(c.turn):.0f}°" for c in corners[:most]]
    more = f" and {len(corners) - most} more" if len(corners) > most else ""
    return ", ".join(named) + more


def _array(path: Path, name: str) -> np.ndarray:
    """A ``.npy`` file's one array of real numbers (pickles refused)."""
    try:
        loaded = np.load(path, allow_pickle=False)
    except (ValueError, EOFError):  # not an array file, or a pickle
        raise ValueError(f"{name}: not a NumPy array file") from None
    if not isinstance(loaded, np.ndarray):  # an .npz archive
        loaded.close()
        raise ValueError(f"{name}: an archive of arrays, not one array")
    if loaded.dtype.kind not in "iuf":
        raise ValueError(f"{name}: its array does not hold real numbers")
    if loaded.ndim != 2 or loaded.shape[1:] != (3,):
        raise ValueError(f"{name}: its array has shape {loaded.shape}, not (k, 3)")
    return loaded.astype(float)


def _table(data: bytes, delimiter: str | None, name: str) -> tuple[np.ndarray, list[int]]:
    """A text file's points, three numbers a line, and the line (from 1) each is on."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{name}: not a text file (UTF-8)") from None
    if "\0" in text:
        raise ValueError(f"{name}: not a text file")
    rows, lines = [], []
    for number, line in enumerate(text.split("\n"), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            row = [float(field) for field in line.split(delimiter)]
        except ValueError:
            row = []
        if len(row) != 3:
            apart = "separated by commas" if delimiter else "separated by spaces"
            raise ValueError(f"{name}: line {number} is not three numbers {apart}")
        rows.append(row)
        lines.append(number)
    if not rows:
        raise ValueError(f"{name}: no points")
    return np.array(rows), lines


def _problem(points: np.ndarray, lines: list[int] | None) -> str:
    """What is wrong with a curve's points (m), or ""."""

    def where(i: int) -> str:
        return f"point {i}" if lines is None else f"point {i} (line {lines[i]})"

    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        return f"{where(bad[0])} is not a finite number (NaN or infinite)"
    if len(points) < MIN_POINTS:
        return f"{len(points)} point{'s' * (len(points) != 1)}: a curve to bend has {MIN_POINTS} at least"
    far = np.flatnonzero(np.abs(points).max(axis=1) > MAX_SIZE)
    if len(far):
        return f"{where(far[0])} lies beyond ±{MAX_SIZE * 1e3:.0f} mm, the most a curve's coordinates may be"
    gaps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    same = np.flatnonzero(gaps < MIN_GAP)
    if len(same):
        return f"{where(same[0] + 1)} repeats the point before it (less than {MIN_GAP * 1e3:g} mm from it)"
    if gaps.sum() > MAX_SIZE:
        return f"{gaps.sum() * 1e3:.0f} mm long, longer than a curve may be ({MAX_SIZE * 1e3:.0f} mm)"
    if turns(points).sum() < MIN_TURN:
        return "a straight line: it turns nowhere, nothing to bend"
    return ""
