"""Which way the imports run (docs/architecture.md): the runtime knows no cell; skills are plain Python;
actions and conditions reach devices through the bus, never a driver; drivers build and tick no tree.

Read from the source (every import statement, also those inside functions), and checked again
by importing: what a module pulls in at run time is what a user pays for.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parent.parent / "shokunin"
CELL = (
    "shokunin.skills",
    "shokunin.drivers",
    "shokunin.scene",
    "shokunin.bus",
    "shokunin.cell",
    "shokunin.actions",
    "shokunin.conditions",
    "shokunin.faults",
    "shokunin.cli",
)
TREE_NODES = (  # the runtime's behaviours and what builds and ticks them (its clock and errors are for all)
    "py_trees",
    "shokunin.runtime.node",
    "shokunin.runtime.async_action",
    "shokunin.runtime.controls",
    "shokunin.runtime.decorators",
    "shokunin.runtime.leaves",
    "shokunin.runtime.build",
    "shokunin.runtime.runner",
)
RULES = {  # folder -> the modules its files may not import (docs/architecture.md, "Imports run one way")
    "runtime": CELL + ("zenoh", "pinocchio", "open3d", "torch"),  # it knows no cell
    "skills": (  # plain Python: no tree, no bus, no device
        "py_trees",
        "zenoh",
        "shokunin.runtime",
        "shokunin.actions",
        "shokunin.conditions",
        "shokunin.drivers",
        "shokunin.bus",
        "shokunin.cell",
        "shokunin.scene",
        "shokunin.cli",
    ),
    "actions": ("shokunin.drivers", "shokunin.cli"),  # a leaf reaches a device through the bus, never its driver
    "conditions": ("shokunin.drivers", "shokunin.cli"),
    "drivers": TREE_NODES + ("shokunin.actions", "shokunin.conditions", "shokunin.cell", "shokunin.cli"),
}


def imported(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import of {node.module}"
            names.append(node.module or "")
        elif isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
    return names


def broken(folder: str, path: Path) -> list[str]:
    """The imports of the file at ``path`` that the rule of ``folder`` forbids."""
    return [name for name in imported(path) if any(name == b or name.startswith(b + ".") for b in RULES[folder])]


@pytest.mark.parametrize("folder", sorted(RULES))
def test_each_layer_imports_only_what_lies_below_it(folder):
    for path in sorted((PACKAGE / folder).rglob("*.py")):
        assert not broken(folder, path), f"{path.relative_to(PACKAGE.parent)} imports {broken(folder, path)}"


@pytest.mark.parametrize(
    ("folder", "text"),
    [
        ("actions", "from shokunin.drivers.camera import shape_mesh\n"),
        ("conditions", "def f():\n    import shokunin.drivers.arm\n"),
        ("skills", "from shokunin.runtime.node import Action\n"),
        ("drivers", "from shokunin.actions.motion import arm_state\n"),
        ("drivers", "from shokunin.runtime.async_action import AsyncAction\n"),
        ("runtime", "def f():\n    from shokunin.drivers.host import DriverHost\n"),
    ],
)
def test_a_rule_would_catch_a_bad_import(tmp_path, folder, text):
    bad = tmp_path / "bad.py"
    bad.write_text(text)
    assert broken(folder, bad), f"{folder} would let {text!r} through"


def test_a_driver_may_use_the_clock_and_errors_and_an_action_the_bus(tmp_path):
    fine = tmp_path / "fine.py"
    fine.write_text("from shokunin.runtime.clock import SimClock\nfrom shokunin.runtime.errors import LoadError\n")
    assert broken("drivers", fine) == []
    fine.write_text(
        "from shokunin.bus import points_from_reply\nfrom shokunin.skills.geometry.meshes import shape_mesh\n"
    )
    assert broken("actions", fine) == []


def loaded_by(modules: list[str], prefixes: tuple[str, ...]) -> list[str]:
    code = (
        f"import sys; import {', '.join(modules)}; print(sorted(m for m in sys.modules if m.startswith({prefixes!r})))"
    )
    return eval(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


def test_the_runtime_loads_nothing_of_the_cell_even_with_every_node_registered():
    from shokunin.runtime import registry

    runtime = [f"shokunin.runtime.{p.stem}" for p in (PACKAGE / "runtime").glob("*.py") if p.stem != "__init__"]
    assert loaded_by(runtime, CELL + ("zenoh", "pinocchio", "open3d", "torch")) == []
    assert registry.node_class("DrawStroke") is not None  # the cell's nodes come in through the entry points


def test_importing_every_skill_loads_neither_py_trees_nor_zenoh():
    skills = [".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts) for p in (PACKAGE / "skills").rglob("*.py")]
    assert loaded_by([m.removesuffix(".__init__") for m in skills], ("py_trees", "zenoh", "shokunin.runtime")) == []


HEAVY = ("pinocchio", "coal", "open3d", "torch")


def test_validating_showing_and_listing_nodes_imports_no_heavy_library():
    """Node metadata is known without them (shokunin/lazy.py): they load when a tree is run."""
    from shokunin.runtime.loader import BUILTIN_TREES

    commands = [["nodes"], ["nodes", "--json"]] + [
        command
        for tree in sorted(str(p) for p in BUILTIN_TREES.glob("*.yaml"))
        for command in (["validate", tree], ["show", tree], ["show", tree, "--format", "btcpp-xml"])
    ]
    code = f"""
import contextlib, io, sys, types
from shokunin.cli import main
for command in {commands!r}:
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(command) == 0, command
imported = [m for m in {HEAVY!r} if type(sys.modules.get(m)) is types.ModuleType]  # not a lazy module
print(imported + [m for m in sys.modules if m.startswith(("scipy.spatial", "scipy.interpolate", "scipy.optimize"))])
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert eval(run.stdout) == []


def test_running_a_tree_loads_its_nodes_libraries_first(tmp_path):
    tree = tmp_path / "t.yaml"
    tree.write_text("tree: t\nroot: AlwaysSuccess\n")
    code = f"""
import sys, types
from shokunin.cli import main
assert main(["run", {str(tree)!r}]) == 0
print([m for m in ("pinocchio", "open3d") if type(sys.modules.get(m)) is not types.ModuleType])
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert eval(run.stdout.splitlines()[-1]) == []


WALL_SLEEP = re.compile(r"(?<![\w.])time\.sleep\(|from time import[^\n]*\bsleep\b")
REAL_SOCKETS = {"test_driver_leak.py"}  # waits for the drivers' sockets to close, which is wall time by nature


def wall_sleeps(folder: Path) -> list[str]:
    """The driver tests that sleep wall time: they wait on simulated state instead (tests/support.py
    ``Lockstep``, ``eventually``), or pass and fail with the machine's load."""
    return [
        f"{path.name}:{text[: match.start()].count(chr(10)) + 1}"
        for path in sorted(folder.glob("*.py"))
        if path.name not in REAL_SOCKETS
        for text in [path.read_text()]
        for match in WALL_SLEEP.finditer(text)
    ]


def test_the_driver_tests_sleep_no_wall_time():
    assert wall_sleeps(PACKAGE.parent / "tests" / "drivers") == []


def test_the_sleep_rule_would_catch_a_wall_sleep(tmp_path):
    (tmp_path / "test_x.py").write_text("import time\n\nh.context.time.sleep(1.0)\ntime.sleep(0.3)\n")
    (tmp_path / "test_y.py").write_text("from time import monotonic, sleep\n")
    assert wall_sleeps(tmp_path) == ["test_x.py:4", "test_y.py:1"]
