"""Nodes of one's own: a plug-in package (examples/shokunin_battery) adds an action, a condition
and a tree without editing shokunin — found through its entry point, or named with --nodes."""

import os
import subprocess
import sys
from pathlib import Path

from shokunin.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "shokunin_battery"
TREE = EXAMPLE / "shokunin_battery" / "trees" / "battery.yaml"


def shokunin(*args: str, pythonpath: list[Path]) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, pythonpath)))
    return subprocess.run([sys.executable, "-m", "shokunin.cli", *args], capture_output=True, text=True, env=env)


def installed(tmp_path: Path) -> Path:
    """The example as pip would leave it: its package on the path and its metadata (the entry
    point) in a dist-info folder beside it."""
    info = tmp_path / "shokunin_battery-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: shokunin-battery\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[shokunin.nodes]\nbattery = shokunin_battery.nodes\n")
    return tmp_path


def test_an_installed_plug_in_adds_its_nodes_to_the_catalogue_and_its_tree_runs(tmp_path):
    path = [installed(tmp_path), EXAMPLE]
    listed = shokunin("nodes", pythonpath=path)
    assert listed.returncode == 0, listed.stderr
    assert "BatteryAbove (condition): SUCCESS while the battery's charge is above" in listed.stdout
    assert "Charge (action)" in listed.stdout and "DrawStroke (action)" in listed.stdout
    run = shokunin("run", str(TREE), "--set", "charge=0.4", pythonpath=path)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "enough charge/Charge" in run.stdout and "charge: 1.0" in run.stdout  # charged before it went
    enough = shokunin("run", str(TREE), "--set", "charge=0.8", pythonpath=path)
    assert enough.returncode == 0 and "Charge" not in enough.stdout and "charge: 0.8" in enough.stdout


def test_without_the_plug_in_its_nodes_are_unknown_and_nodes_names_a_module_to_load(capsys):
    assert main(["validate", str(TREE)]) == 2
    assert "unknown node type 'BatteryAbove'" in capsys.readouterr().out
    assert main(["validate", str(TREE), "--nodes", str(EXAMPLE / "shokunin_battery" / "nodes.py")]) == 0
    assert main(["validate", str(TREE), "--nodes", "no_such_module"]) == 2
    assert "--nodes no_such_module: cannot import it: ModuleNotFoundError" in capsys.readouterr().err
