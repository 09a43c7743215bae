"""The docs stay true to the code."""

import io
from pathlib import Path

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
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m pytest -q" in readme and "python -m pytest -q" in ci
    assert "shokunin run draw" in readme


def test_the_tree_authoring_example_runs(tmp_path):
    text = (ROOT / "docs" / "tree-authoring.md").read_text()
    example = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "tidy.yaml").write_text(example)
    result = run_tree(load_tree(tmp_path / "tidy.yaml", {"settle_s": 0.01}), stream=io.StringIO())
    assert result.status == "SUCCESS"
