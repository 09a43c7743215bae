"""Strokes in: the JSON format, SVG paths and Hershey text; resampling, fitting, lattices; bad input."""

import json

import numpy as np
import pytest

from shokunin.skills.draw.strokes import Stroke, StrokeError, fit, lattice, load_strokes, resample, text_strokes


def write(tmp_path, doc, name="s.json"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


def test_json_strokes_in_millimetres_with_their_pens(tmp_path):
    strokes = load_strokes(
        write(tmp_path, {"strokes": [{"pen": "red", "points": [[0, 0], [10, 0]]}, {"points": [[0, 5], [0, 15]]}]})
    )
    assert [s.pen for s in strokes] == ["red", "black"]
    assert np.allclose(strokes[0].points, [[0, 0], [0.01, 0]]) and strokes[1].length == pytest.approx(0.01)


@pytest.mark.parametrize(
    "doc,message",
    [
        ({"strokes": []}, "no strokes"),
        ({"strokes": [{"points": [[0, 0]]}]}, "stroke 0 needs at least 2 points"),
        (
            {"strokes": [{"points": [[0, 0], [1, 1]]}, {"points": [[0, 0], ["a", 1]]}]},
            "stroke 1 points must be [x, y] numbers",
        ),
        ('{"strokes": [{"points": [[0, 0], [NaN, 1]]}]}', "stroke 0 point 1 is not finite"),
        ({"strokes": [{"points": [[0, 0], [0, 0]]}]}, "stroke 0 has no length"),
        ({"units": "m", "strokes": [{"points": [[0, 0], [50, 0]]}]}, "are the units right?"),
        ({"units": "inch", "strokes": []}, "units must be m or mm"),
        ({"strokes": [{"pen": 3, "points": [[0, 0], [1, 0]]}]}, "stroke 0 pen must be a name"),
        ("[1, 2", "cannot read strokes"),
    ],
)
def test_bad_strokes_say_what_and_where(tmp_path, doc, message):
    path = write(tmp_path, doc)
    with pytest.raises(StrokeError) as info:
        load_strokes(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_svg_paths_are_sampled_at_the_step_with_their_colours(tmp_path):
    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">'
        '<path d="M 10 10 L 50 10" stroke="red" fill="none"/>'
        '<path d="M 10 50 C 10 20 50 20 50 50" stroke="blue" fill="none"/></svg>'
    )
    strokes = load_strokes(write(tmp_path, svg, "d.svg"))
    assert [s.pen for s in strokes] == ["#ff0000", "#0000ff"]
    line, curve = strokes
    assert line.length == pytest.approx(0.04, rel=1e-6) and np.allclose(line.points[0], [0.01, -0.01])
    steps = np.linalg.norm(np.diff(curve.points, axis=0), axis=1)
    assert steps.max() <= 0.0005 * 1.05 and curve.points[:, 1].max() == pytest.approx(
        -0.0275, abs=5e-4
    )  # the curve's top, y up


def test_text_in_four_colours_gives_each_letter_its_pen():
    pens = ["black", "red", "green", "blue"]
    strokes = text_strokes("DRAW", height=0.02, pens=pens)
    assert [s.pen for s in strokes if s.pen != "black"] and {s.pen for s in strokes} == set(pens)
    first = {pen: min(s.points[:, 0].min() for s in strokes if s.pen == pen) for pen in pens}
    assert first["black"] < first["red"] < first["green"] < first["blue"]  # letter by letter, left to right
    every = np.vstack([s.points for s in strokes])
    assert every[:, 1].max() - every[:, 1].min() == pytest.approx(0.02, rel=0.3)
    with pytest.raises(StrokeError, match="nothing to draw"):
        text_strokes("   ")


def test_resample_fit_and_lattice():
    stroke = resample(Stroke(np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.005]])), 0.002)
    steps = np.linalg.norm(np.diff(stroke.points, axis=0), axis=1)
    assert (
        len(stroke.points) == 9 and np.all(steps <= 0.015 / 8 + 1e-12) and np.allclose(stroke.points[-1], [0.01, 0.005])
    )
    assert np.allclose(steps[:5], 0.015 / 8)  # equal steps along the stroke (the one across the corner is a chord)
    fitted = fit([Stroke(np.array([[0.0, 0.0], [0.2, 0.1]]))], 0.08, 0.08)
    assert np.allclose(fitted[0].points, [[-0.04, -0.02], [0.04, 0.02]])
    grid = lattice()
    assert len(grid) == 18 and all(len(s.points) == 81 for s in grid)
    assert np.allclose(np.diff(grid[0].points[:, 0]), 0.001)
    assert len(lattice(0.06, 7, 61)) == 14
