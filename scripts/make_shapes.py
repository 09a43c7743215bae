"""Write the bend workflow's shipped goal shapes to ``shokunin/data/shapes/*.csv`` (mm, one point a
line, as a user's curve file is).

    python scripts/make_shapes.py

The thesis names a chair, a heart, a hook and a triangle among the goal curves of its public code
but describes none of them, so they are drawn here from what the names say, sized like its other
goals (150–270 mm of wire, straights of 35–80 mm, as the pentagon's 50 mm and the 3D
polygon's 40 mm), and only as sharp as a bending machine makes them: a corner turning further
than the 3D polygon's 90° is rounded to ``CORNER_RADIUS``, a little wider than the roller's 9.2 mm
bend radius, since a roller cannot bend a wire tighter than itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "shokunin" / "data" / "shapes"
CORNER_RADIUS = 10.0  # mm
ARC_STEP = 0.5  # mm between an arc's points


def arc(centre, radius: float, start: float, stop: float) -> np.ndarray:
    """Points on a circle in the xy plane from angle ``start`` to ``stop`` (rad), ``ARC_STEP`` apart."""
    count = max(2, int(np.ceil(abs(stop - start) * radius / ARC_STEP)) + 1)
    t = np.linspace(start, stop, count)
    return np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t), np.zeros(count)])


def rounded(corners: np.ndarray, radius: float) -> np.ndarray:
    """A planar (xy) polyline with each inner corner replaced by an arc of ``radius`` tangent to
    both of its sides."""
    points = [corners[0]]
    for before, corner, after in zip(corners[:-2], corners[1:-1], corners[2:]):
        a, b = (before - corner) / np.linalg.norm(before - corner), (after - corner) / np.linalg.norm(after - corner)
        half = np.arccos(np.clip(a @ b, -1.0, 1.0)) / 2  # half the angle inside the corner
        back = radius / np.tan(half)  # where the arc meets each side, from the corner
        centre = corner + (a + b) / np.linalg.norm(a + b) * radius / np.sin(half)
        start, stop = corner + a * back - centre, corner + b * back - centre
        begin, end = np.arctan2(start[1], start[0]), np.arctan2(stop[1], stop[0])
        end = begin + np.angle(np.exp(1j * (end - begin)))  # the short way round
        points.extend(arc(centre, radius, begin, end))
    points.append(corners[-1])
    return np.array(points)


def triangle(side: float = 80.0) -> np.ndarray:
    """Three sides of ``side`` mm in a plane, closing on the start, their two corners of 120° rounded."""
    corners = np.array([[0.0, 0.0, 0.0], [side, 0.0, 0.0], [side / 2, side * np.sqrt(3) / 2, 0.0], [0.0, 0.0, 0.0]])
    return rounded(corners, CORNER_RADIUS)


def hook(shank: float = 80.0, radius: float = 20.0, tip: float = 15.0) -> np.ndarray:
    """A J: a straight shank of ``shank`` mm, a half turn of ``radius`` mm and a tip of ``tip`` mm
    back along the shank."""
    turn = arc((shank, radius), radius, -np.pi / 2, np.pi / 2)
    return np.vstack([[0.0, 0.0, 0.0], turn, [shank - tip, 2 * radius, 0.0]])


def heart(side: float = 40.0) -> np.ndarray:
    """A square of ``side`` mm stood on a corner, with a half circle on each of its two upper
    sides: from the bottom point up the right side, over the right lobe into the dip, over the
    left lobe and down the left side to the bottom point. The dip is a 90° corner."""
    half = side / np.sqrt(2)  # the square's corners lie this far from its centre line, each way
    right = arc((half / 2, 1.5 * half), side / 2, -np.pi / 4, 3 * np.pi / 4)
    left = arc((-half / 2, 1.5 * half), side / 2, np.pi / 4, 5 * np.pi / 4)
    return np.vstack([[0.0, 0.0, 0.0], right, left[1:], [0.0, 0.0, 0.0]])


def chair(leg: float = 35.0, seat: float = 35.0, back: float = 45.0) -> np.ndarray:
    """A chair's frame in one wire, every corner 90°: up the front left leg, back along the seat's
    left side, up the back rest, across its top, down it, forward along the seat's right side
    and down the front right leg."""
    steps = np.array(
        [[0, 0, leg], [seat, 0, 0], [0, 0, back], [0, seat, 0], [0, 0, -back], [-seat, 0, 0], [0, 0, -leg]], float
    )
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


SHAPES = {"triangle": triangle, "hook": hook, "heart": heart, "chair": chair}


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, make in SHAPES.items():
        header = f"{name}: x, y, z (mm), one point a line; written by scripts/make_shapes.py"
        np.savetxt(OUT / f"{name}.csv", make(), delimiter=",", fmt="%.4f", header=header)
        print(OUT / f"{name}.csv")


if __name__ == "__main__":
    main()
