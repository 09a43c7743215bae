"""A robot of your own: a scene names an arm by its URDF and SRDF (here the Unitree Z1 from
example-robot-data, whose last link has its tool axis along x), and every file or figure that is
missing or wrong is a load error naming it; the draw shows it the pen where it reaches."""

from pathlib import Path

import numpy as np
import pytest

from shokunin.actions.draw.common import planner_world
from shokunin.cli import main
from shokunin.runtime.errors import LoadError
from shokunin.scene import SCENES, collision_world, load_scene
from shokunin.skills.draw import drawing
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.robot import Robot, data_root

Z1 = data_root() / "example-robot-data" / "robots" / "z1_description"
Z1_ROBOT = """robot:
  urdf: {urdf}
  srdf: {srdf}
  tcp: {tcp}
  home: {home}
  locked_joints: [jointGripper]              # the Z1's own gripper, which the Hand-E replaces
  dropped_geometry: [gripperStator, gripperMover]
  gripper: {{opening: 50}}
"""
HOME = "[1.0, 1.8, -1.8, 1.4, 0, 0]"  # the hand 19 cm above the table, beside the cylinder


def z1_scene(tmp_path, **robot) -> Path:
    """The cylinder cell with the Z1 on its base, its robot block's keys replaced by ``robot``."""
    keys = {
        "urdf": Z1 / "urdf" / "z1.urdf",
        "srdf": Z1 / "srdf" / "z1.srdf",
        "tcp": "{frame: link06, xyz: [51, 0, 0], rpy: [0, 90, 0]}",  # the Z1's flange: its tool axis is x
        "home": HOME,
    }
    block = Z1_ROBOT.format(**{**keys, **robot})
    text = (SCENES / "cylinder.yaml").read_text().replace("robot: {arm: ur3, gripper: {opening: 50}}\n", block)
    path = tmp_path / "z1.yaml"
    path.write_text(text)
    return path


def test_the_z1_loads_with_the_hand_e_on_its_flange_and_reaches_the_cylinder(tmp_path):
    scene = load_scene(z1_scene(tmp_path))
    robot = Robot(scene.arm, opening=scene.gripper_opening)
    assert robot.arm == "z1" and robot.nq == 6 and np.allclose(robot.home, [1.0, 1.8, -1.8, 1.4, 0, 0])
    flange = robot.fk(np.zeros(6), "flange")
    assert np.allclose(flange.rotation[:, 2], [1, 0, 0])  # z out of the flange: link06's x at rest
    names = [g.name for g in robot.geometry.geometryObjects]
    assert not any(n.startswith("gripper") for n in names) and "hande_body" in names
    assert collision_world(scene, robot).collision(robot.home) is None


def test_a_base_stands_the_arm_elsewhere_in_the_cell(tmp_path):
    path = z1_scene(tmp_path)
    at_origin = Robot(load_scene(path).arm)
    base = "  base: {xyz: [100, 0, 0], rpy: [0, 0, 90]}  # in the file's millimetres and degrees\n"
    text = path.read_text().replace("  gripper: {opening: 50}\n", "  gripper: {opening: 50}\n" + base)
    path.write_text(text)
    moved = Robot(load_scene(path).arm)
    q = moved.home
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(moved.fk(q).translation, turned @ at_origin.fk(q).translation + [0.1, 0.0, 0.0])
    assert np.allclose(moved.fk(q).rotation, turned @ at_origin.fk(q).rotation)


@pytest.mark.parametrize(
    ("robot", "said"),
    [
        ({"urdf": "arms/z1.urdf"}, "robot.urdf: URDF not found: arms/z1.urdf"),
        ({"srdf": "z1.srdf"}, "robot.srdf: SRDF not found: z1.srdf"),
        ({"tcp": "link6"}, "robot.tcp: no frame 'link6' in z1.urdf (expected link06)"),
        ({"home": "[0, 1, -1]"}, "robot.home: 3 joint positions for the arm's 6 joints"),
        ({"home": "[0, 1, 1, 0, 0, 0]"}, "robot.home: home puts joint3 at 1 rad, outside its -2.88…0"),
    ],
)
def test_what_is_missing_or_wrong_is_a_load_error_naming_it(tmp_path, robot, said):
    path = z1_scene(tmp_path, **robot)
    with pytest.raises(LoadError, match="z1.yaml") as error:
        load_scene(path)
    assert said in str(error.value), str(error.value)


def test_a_mesh_the_urdf_names_must_be_found(tmp_path):
    urdf = tmp_path / "z1.urdf"
    urdf.write_text((Z1 / "urdf" / "z1.urdf").read_text().replace("z1_Link03.dae", "z1_Link03_gone.dae"))
    with pytest.raises(LoadError, match="z1.urdf names 1 mesh file.s. not found: .*z1_Link03_gone.dae"):
        load_scene(z1_scene(tmp_path, urdf=urdf))


def test_an_arm_of_your_own_needs_an_srdf_and_validate_exits_2_naming_it(tmp_path, capsys):
    path = z1_scene(tmp_path)
    path.write_text(path.read_text().replace(f"  srdf: {Z1 / 'srdf' / 'z1.srdf'}\n", ""))
    with pytest.raises(LoadError, match="robot.srdf: no SRDF given"):
        load_scene(path)
    tree = tmp_path / "tree.yaml"
    tree.write_text(f"tree: t\nparams:\n  scene: {path}\nroot:\n  AlwaysSuccess: {{}}\n")
    assert main(["validate", str(tree)]) == 2
    assert "robot.srdf: no SRDF given" in capsys.readouterr().out


def test_the_z1_is_shown_the_pen_where_it_reaches_though_not_at_the_first_view(tmp_path):
    """The Z1's wrist (±87°, the Hand-E 0.31 m past it) cannot hold the pen from behind at the
    camera's first view; the draw takes the first view it reaches, the hand beside the pen."""
    scene = load_scene(z1_scene(tmp_path))
    robot = Robot(scene.arm, opening=scene.gripper_opening)
    pen = scene.pens[0]
    grasps = pen_grasps(pen.length, 2 * pen.radius)
    world = planner_world(scene, robot, pen.name, grasps[0].object_T_tcp.inverse(), touching=True)
    needed = {"z+0mm_a+0", "z-20mm_a+0"}
    shown, views = drawing.show_grasps(
        robot, world, grasps, scene.camera.pose, pen.length, robot.home, pen.name, needed
    )
    assert set(views) == needed and min(views.values()) > 0, views
    shows = drawing.show_poses(scene.camera.pose, pen.length)
    for plan in shown.plans:
        (q,) = plan.configurations
        show = shows[views[plan.grasp.name]]
        assert not drawing.hides_pen(show, plan.grasp, scene.camera.pose.translation, pen.length)
        assert robot.within_limits(q) and world.collision(q) is None
        assert np.allclose(robot.fk(q).homogeneous, (show * plan.grasp.object_T_tcp).homogeneous, atol=1e-3)
