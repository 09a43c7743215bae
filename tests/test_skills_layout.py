"""Skills are plain Python: they import neither py_trees nor zenoh, nor the runtime (SPEC §1)."""

import ast
import subprocess
import sys
from pathlib import Path

SKILLS = Path(__file__).parent.parent / "shokunin" / "skills"


def test_skill_modules_import_no_tree_or_bus_code():
    for path in SKILLS.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
                assert node.level <= 1, f"{path.name} imports from outside skills/: {node.module}"
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                assert not name.startswith(("py_trees", "zenoh")), f"{path.name} imports {name}"


def test_importing_every_skill_loads_neither_py_trees_nor_zenoh():
    modules = ", ".join(f"shokunin.skills.{p.stem}" for p in SKILLS.glob("*.py") if p.stem != "__init__")
    code = f"import sys, {modules}; print(sorted(m for m in sys.modules if m.startswith(('py_trees', 'zenoh'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
