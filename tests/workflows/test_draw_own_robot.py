"""A robot of your own draws: an example-robot-data arm the project ships no scene for (the UR5)
named by its URDF and SRDF in a scene of the user's, the cylinder cell, runs the whole draw
tree. (The Unitree Z1 loads and reaches the camera, tests/skills/test_own_robot.py, but cannot
hold a standing pen from the side on the cylinder: docs/scenes.md.)"""

import io
import json

import pytest

from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import SCENES

UR5_ROBOT = """robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  srdf: package://example-robot-data/robots/ur_description/srdf/ur5.srdf
  tcp: tool0
  home: [0, -1.2, 1.4, -1.8, -1.57, 0]
  gripper: {opening: 50}
"""


@pytest.mark.slow
def test_a_ur5_of_your_own_draws_the_circle_on_the_cylinder(tmp_path):
    scene = tmp_path / "ur5.yaml"
    cylinder = (SCENES / "cylinder.yaml").read_text()
    scene.write_text(cylinder.replace("robot: {arm: ur3, gripper: {opening: 50}}\n", UR5_ROBOT))
    journal = tmp_path / "journal.jsonl"
    tree = load_tree("draw", {"scene": str(scene)})
    result = run_tree(
        tree, journal_path=str(journal), stream=io.StringIO(), resources=Cell.for_tree(tree), timeout_s=240
    )
    figures = json.loads(journal.read_text().splitlines()[-1])
    assert result.status == "SUCCESS", result.message
    assert figures["robot"] == "ur5_robot" and figures["coverage"] >= 0.95, figures
    assert figures["in_hand_error_mm"][0] < 2.0, figures
