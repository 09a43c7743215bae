"""A robot of your own draws: an example-robot-data arm the project ships no scene for (the UR5)
named by its URDF and SRDF in a scene of the user's, the cylinder cell, runs the whole draw
tree, on either engine (MuJoCo compiles the same URDF's collision meshes). (The Unitree Z1
loads and reaches the camera, tests/skills/test_own_robot.py, but cannot hold a standing pen
from the side on the cylinder: docs/scenes.md.)"""

import io
import json

import pytest
from support import ur5_cylinder_scene

from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["native", "mujoco"])
def test_a_ur5_of_your_own_draws_the_circle_on_the_cylinder(tmp_path, engine):
    scene = ur5_cylinder_scene(tmp_path)
    journal = tmp_path / "journal.jsonl"
    tree = load_tree("draw", {"scene": str(scene)})
    cell = Cell.for_tree(tree, engine=engine)
    result = run_tree(tree, journal_path=str(journal), stream=io.StringIO(), resources=cell, timeout_s=240)
    figures = json.loads(journal.read_text().splitlines()[-1])
    assert result.status == "SUCCESS", result.message
    assert figures["robot"] == "ur5_robot" and figures["coverage"] >= 0.95, figures
    assert figures["in_hand_error_mm"][0] < 2.0, figures
