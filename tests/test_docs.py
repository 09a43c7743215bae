"""The docs stay true to the code."""

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from shokunin.bus import free_endpoint
from shokunin.cli import nodes_markdown
from shokunin.runtime.loader import load_tree
from shokunin.runtime.registry import catalogue
from shokunin.runtime.runner import run_tree

ROOT = Path(__file__).parent.parent


def test_node_catalogue_doc_is_the_generated_one():
    built_in = [node for node in catalogue() if node["module"].startswith("shokunin.")]
    assert (ROOT / "docs" / "nodes.md").read_text() == nodes_markdown(built_in), (
        "run: shokunin nodes --markdown > docs/nodes.md"
    )


def test_readme_commands_are_what_ci_runs():
    """.ci/run runs the README's two set-up commands as they are written."""
    readme = (ROOT / "README.md").read_text()
    commands = readme.split("## Set up", 1)[1].split("```\n", 2)[1].strip().splitlines()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert len(commands) == 2 and "shokunin run draw" in commands[0] and commands[1].endswith("python -m pytest -q")
    assert all(command in ci for command in commands), commands


def snippets() -> list[tuple[str, str]]:
    """Every Python snippet of docs/, named by its file and line."""
    found = []
    for doc in sorted((ROOT / "docs").glob("*.md")):
        text = doc.read_text()
        for match in re.finditer(r"```python\n(.*?)```", text, re.S):
            found.append((f"{doc.name}:{text[: match.start()].count(chr(10)) + 1}", match.group(1)))
    return found


@pytest.mark.parametrize("code", [code for _, code in snippets()], ids=[where for where, _ in snippets()])
def test_the_python_snippets_of_the_docs_run_as_written(code, tmp_path):
    """Run as from the repository root, as a reader would; one that talks to drivers on the bus gets
    `shokunin drivers` served on the endpoint it names (moved to a free port)."""
    drivers = None
    if "tcp/127.0.0.1:7447" in code:
        endpoint = free_endpoint()
        code = code.replace("tcp/127.0.0.1:7447", endpoint)
        drivers = subprocess.Popen(
            [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint], stdout=subprocess.PIPE, text=True
        )
        assert "serving" in drivers.stdout.readline()
    try:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        (tmp_path / "examples").symlink_to(ROOT / "examples")  # the reader's checkout, without its clutter
        ran = subprocess.run(
            [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
        )
    finally:
        if drivers is not None:
            drivers.terminate()
            drivers.wait(10)
    assert ran.returncode == 0, ran.stdout + ran.stderr


def test_the_example_trees_are_the_documented_ones():
    text = (ROOT / "docs" / "tree-authoring.md").read_text()
    assert (ROOT / "examples" / "tidy.yaml").read_text() == text.split("```yaml\n", 1)[1].split("```", 1)[0]


def test_the_tree_authoring_example_runs(tmp_path):
    text = (ROOT / "docs" / "tree-authoring.md").read_text()
    example = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "tidy.yaml").write_text(example)
    result = run_tree(load_tree(tmp_path / "tidy.yaml", {"settle_s": 0.01}), stream=io.StringIO())
    assert result.status == "SUCCESS"
