"""Strokes in: the JSON format, SVG paths and Hershey text; resampling, fitting, lattices; bad input."""

import importlib.util
import json
import time
from pathlib import Path

import numpy as np
import pytest

from shokunin.actions.draw.mapping import drawing_strokes
from shokunin.skills.draw.strokes import (
    MAX_STROKES,
    NATIVE,
    Stroke,
    StrokeError,
    fit,
    lattice,
    load_strokes,
    resample,
    text_strokes,
)

SVG = '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" {}>{}</svg>'
MM100 = 'width="100mm" height="100mm" viewBox="0 0 100 100"'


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


def test_svg_draws_only_what_a_viewer_strokes(tmp_path):
    shapes = (
        '<rect x="0" y="0" width="100" height="100" fill="none" opacity="0"/>'  # an invisible frame
        '<rect x="5" y="5" width="90" height="90" fill="yellow"/>'  # a fill: no outline to draw
        '<path d="M 10 10 L 90 10" fill="none"/>'  # no stroke at all
        '<path d="M 10 20 L 90 20" stroke="none"/>'
        '<path d="M 10 30 L 90 30" stroke="red" stroke-opacity="0"/>'
        '<path d="M 10 40 L 90 40" stroke="red" stroke-width="0"/>'
        '<path d="M 10 45 L 90 45" stroke="rgba(255, 0, 0, 0)"/>'
        '<g opacity="0"><path d="M 10 50 L 90 50" stroke="red" opacity="1"/></g>'  # hidden with its group
        '<g style="display: none"><path d="M 10 60 L 90 60" stroke="red"/></g>'
        '<g visibility="hidden"><path d="M 10 70 L 90 70" stroke="red"/>'
        '<path d="M 10 75 L 50 75" stroke="green" visibility="visible"/></g>'  # a child may show itself
        '<marker id="m"><path d="M 0 0 L 5 0" stroke="red"/></marker>'  # drawn at a vertex by viewers, not here
        '<symbol id="s"><path d="M 0 0 L 20 0" stroke="blue"/></symbol><use xlink:href="#s" x="10" y="90"/>'
        '<path d="M 10 80 L 90 80" stroke="black"/>'
    )
    strokes = load_strokes(write(tmp_path, SVG.format(MM100, shapes), "d.svg"))
    assert [(s.pen, round(s.length * 1e3, 3), round(-s.points[0, 1] * 1e3, 3)) for s in strokes] == [  # mm
        ("#008000", 40.0, 75.0),
        ("#0000ff", 20.0, 90.0),  # the symbol where the use puts it, once
        ("#000000", 80.0, 80.0),
    ]


def test_svg_keeps_its_physical_size_with_size_native(tmp_path):
    # 72 pt = 1 in = 96 px: the unitless coordinates are CSS pixels, so the line is 25.4 mm long
    path = write(tmp_path, SVG.format('width="72pt" height="72pt"', '<path d="M 0 0 L 96 0" stroke="black"/>'), "d.svg")
    assert load_strokes(path)[0].length == pytest.approx(0.0254)
    native = drawing_strokes(str(path), NATIVE, 0.002, ["black"])
    assert native[0].length == pytest.approx(0.0254)
    assert np.allclose(native[0].points[[0, -1]], [[-0.0127, 0], [0.0127, 0]])  # centred, not scaled
    assert drawing_strokes(str(path), 0.06, 0.002, ["black"])[0].length == pytest.approx(0.06)  # size scales from there
    viewbox = SVG.format('width="2in" height="1in" viewBox="0 0 200 100"', '<path d="M 0 50 L 200 50" stroke="black"/>')
    assert load_strokes(write(tmp_path, viewbox, "v.svg"))[0].length == pytest.approx(0.0508)
    assert drawing_strokes("text:HI", NATIVE, 0.002, ["black"])  # text at its own 20 mm height
    with pytest.raises(StrokeError, match="the circle has no size of its own"):
        drawing_strokes("circle", NATIVE, 0.002, ["black"])
    centred = fit([Stroke(np.array([[0.0, 0.0], [0.2, 0.1]]))], NATIVE, NATIVE)
    assert np.allclose(centred[0].points, [[-0.1, -0.05], [0.1, 0.05]])


@pytest.mark.parametrize(
    "size,step", [(-0.06, 0.002), (float("nan"), 0.002), (0.06, 0.0), (0.06, float("inf")), (True, 0.002)]
)
def test_drawing_strokes_refuse_a_size_or_step_that_is_not_a_length(size, step):
    with pytest.raises(StrokeError, match="must be a positive number of m"):
        drawing_strokes("circle", size, step, ["black"])


@pytest.mark.parametrize(
    "content,message",
    [
        ("", "no visible stroked shapes"),
        ('<path d="M 0 0 L 10 10" fill="black"/>', "no visible stroked shapes"),
        ('<path d="M 5 5" stroke="black"/>', "no visible stroked shapes"),  # a move draws nothing
        (
            '<g id="a"><path d="M 0 0 L 1 1" stroke="black"/><use xlink:href="#a"/></g>',
            "repeats an element that holds it",
        ),
    ],
)
def test_svg_with_nothing_to_draw_is_refused(tmp_path, content, message):
    path = write(tmp_path, SVG.format(MM100, content), "d.svg")
    with pytest.raises(StrokeError, match=message):
        load_strokes(path)


def test_huge_svgs_are_refused_before_they_are_built(tmp_path):
    paths = "".join(f'<path d="M {i % 100} 0 L {i % 100} 10" stroke="black"/>' for i in range(100_000))
    many = write(tmp_path, SVG.format(MM100, paths), "many.svg")
    started = time.perf_counter()
    with pytest.raises(StrokeError, match=f"100000 shapes and subpaths .*at most {MAX_STROKES} strokes"):
        load_strokes(many)
    assert time.perf_counter() - started < 5.0  # counted, not mapped (23 s before)
    group = '<g id="g0"><path d="M 0 0 L 1 1" stroke="black"/></g>' + "".join(
        f'<g id="g{i + 1}"><use xlink:href="#g{i}"/><use xlink:href="#g{i}"/></g>' for i in range(40)
    )
    with pytest.raises(StrokeError, match="2199023255551 shapes"):  # 2^41 - 1, each use counted as what it repeats
        load_strokes(write(tmp_path, SVG.format(MM100, group), "uses.svg"))
    line = "M 0 0 " + " ".join(f"L {i % 100} {i * 7 % 100}" for i in range(60_000))
    with pytest.raises(StrokeError, match="coordinates"):
        load_strokes(write(tmp_path, SVG.format(MM100, f'<path d="{line}" stroke="black"/>'), "long.svg"))
    with pytest.raises(StrokeError, match=f"at most {MAX_STROKES}"):
        load_strokes(write(tmp_path, {"strokes": [{"points": [[0, 0], [1, 0]]}] * (MAX_STROKES + 1)}))


@pytest.mark.parametrize("name", ["passwd", "passwd.svg", "passwd.json"])
def test_a_file_that_is_not_a_drawing_is_not_quoted(tmp_path, name):
    secret = "root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n"
    path = write(tmp_path, secret, name)
    with pytest.raises(StrokeError) as info:
        load_strokes(path)
    assert str(path) in str(info.value) and "root" not in str(info.value).replace(str(tmp_path), "")
    assert "bash" not in str(info.value) and "cannot read" in str(info.value)


def test_not_an_svg_nor_readable(tmp_path):
    xml = write(tmp_path, '<html><body password="hunter2"/></html>', "page.svg")
    with pytest.raises(StrokeError, match="root element is not <svg>") as info:
        load_strokes(xml)
    assert "hunter2" not in str(info.value) and "html" not in str(info.value).replace(str(tmp_path), "")
    with pytest.raises(StrokeError, match="No such file"):
        load_strokes(tmp_path / "none.svg")
    binary = tmp_path / "b.json"
    binary.write_bytes(b"\xff\xfe\x00secret")
    with pytest.raises(StrokeError, match="not UTF-8") as info:
        load_strokes(binary)
    assert "secret" not in str(info.value) and "xff" not in str(info.value)


def test_an_svg_another_package_ships_is_refused_for_its_fills():
    spec = importlib.util.find_spec("hypothesis")
    favicon = Path(spec.origin).parent / "extra/hypofuzz/frontend/dist/favicon/favicon.svg" if spec else None
    if favicon is None or not favicon.is_file():
        pytest.skip("hypothesis's favicon is not installed")
    with pytest.raises(StrokeError, match="no visible stroked shapes"):  # an icon of fills, with its clip paths
        load_strokes(favicon)
