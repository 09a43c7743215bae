"""The draw tree's own data, refused when the tree loads (validate and run alike): a drawing that
is not one, nothing to draw, a size or step that is not a length, more than can be drawn."""

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shokunin.actions.draw.mapping import drawing_strokes
from shokunin.cli import main
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree

SVG = '<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">{}</svg>'


def refusal(overrides) -> str:
    with pytest.raises(LoadError) as info:
        load_tree("draw", overrides)
    assert "MapStrokes" in str(info.value) and "draw.yaml:" in str(info.value)  # the node, by file and line
    return str(info.value)


def svg(tmp_path, content, name="d.svg") -> str:
    path = tmp_path / name
    path.write_text(SVG.format(content))
    return str(path)


def test_a_visible_drawing_loads_at_its_own_size(tmp_path):
    frame = '<rect width="100" height="100" fill="none" opacity="0"/>'  # invisible: not drawn
    drawing = svg(tmp_path, frame + '<path d="M 10 10 L 50 10" stroke="red"/>')
    assert load_tree("draw", {"drawing": drawing, "size": "native"})
    assert load_tree("draw", {"drawing": drawing, "size": 0.04})


@pytest.mark.parametrize(
    "content,message",
    [
        ("", "no visible stroked shapes"),
        ('<rect width="100" height="100" fill="none" opacity="0"/>', "no visible stroked shapes"),
        ('<g style="display:none"><path d="M 10 10 L 50 10" stroke="red"/></g>', "no visible stroked shapes"),
        ('<path d="M 10 10 L 50 10" fill="black"/>', "no visible stroked shapes"),
    ],
)
def test_an_svg_with_nothing_to_draw_is_refused_at_load(tmp_path, content, message):
    assert message in refusal({"drawing": svg(tmp_path, content)})


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"size": -0.06}, "size must be a positive number of m or native, got -0.06"),
        ({"size": 0}, "size must be a positive number"),
        ({"size": "big"}, "size must be a positive number"),
        ({"size": "native"}, "the circle has no size of its own"),
        ({"drawing": "text:" + "A" * 600}, "600 characters (at most 500)"),
    ],
)
def test_a_size_that_is_not_a_length_is_refused_at_load(overrides, message):
    assert message in refusal(overrides)


def test_a_huge_svg_is_refused_at_load_quickly(tmp_path):
    paths = "".join(f'<path d="M {i % 100} 0 L {i % 100} 10" stroke="black"/>' for i in range(100_000))
    started = time.perf_counter()
    assert "100000 shapes and subpaths" in refusal({"drawing": svg(tmp_path, paths)})
    assert time.perf_counter() - started < 10.0  # counted, not mapped: 23 s before


def test_a_file_that_is_not_a_drawing_is_named_not_quoted(tmp_path):
    message = refusal({"drawing": "/etc/passwd"})
    assert "/etc/passwd: cannot read strokes: not JSON" in message and "root" not in message
    secret = tmp_path / "notes.svg"
    secret.write_text("password: hunter2\n")
    message = refusal({"drawing": str(secret)})
    assert "not well-formed XML" in message and "hunter2" not in message
    assert "is not circle, text:WORDS, nor a stroke file" in refusal({"drawing": str(tmp_path / "none.svg")})


@pytest.mark.parametrize("value", ["-0.06", ".nan", ".inf", "native"])
def test_validate_refuses_a_bad_size_with_exit_2(value):
    done = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "validate", "draw", "--set", f"size={value}"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parent,
    )
    assert done.returncode == 2 and "MapStrokes" in done.stderr + done.stdout


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed")
def test_the_tree_drawn_as_graphviz_draws_it(tmp_path):
    """`shokunin show --format svg` (Graphviz: pt, a viewBox, a white page frame with a transparent
    stroke, filled and stroked node boxes, text): drawn at its size, without the page's frame."""
    picture = tmp_path / "draw.svg"
    assert main(["show", "draw", "--format", "svg", "-o", str(picture)]) == 0
    assert load_tree("draw", {"drawing": str(picture), "size": "native"})
    strokes = drawing_strokes(str(picture), "native", 0.002, ["black"])
    every = np.vstack([s.points for s in strokes])
    width = float(picture.read_text().split('width="', 1)[1].split("pt", 1)[0]) * 0.0254 / 72  # the page, m
    drawn = every[:, 0].max() - every[:, 0].min()
    assert 0.9 * width < drawn < width - 0.002  # the boxes and edges, inside the page's 4 pt margins
    assert {s.pen for s in strokes} == {"#000000"}
