"""Scene files: the shipped cells, units, shapes, and located errors for bad ones."""

from pathlib import Path

import numpy as np
import pytest

import shokunin.scenes
from shokunin.cli import main
from shokunin.runtime.errors import LoadError
from shokunin.scene import collision_world, load_scene, sphere_cap_mesh
from shokunin.skills.motion.collision import mesh


@pytest.mark.parametrize("name,kind", [("cylinder", "cylinder"), ("box", "box"), ("sphere_cap", "sphere_cap")])
def test_the_shipped_scenes_load_with_the_thesis_surfaces(name, kind):
    scene = load_scene(name)
    assert scene.arm.name == "ur3" and scene.surface.shape.kind == kind
    assert {"black", "red"} <= {p.name for p in scene.pens}
    assert (scene.camera.width, scene.camera.height) == (1032, 772)
    assert "pen_tray" in scene.regions
    world = collision_world(scene)
    assert {"surface", "table", "black", "red"} <= set(world.kinds)
    assert world.collision(np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])) is None


def test_millimetres_and_degrees_become_metres_and_rotations():
    scene = load_scene("cylinder")
    surface = scene.surface
    assert surface.shape.size == {"radius": 0.05, "length": 0.05}
    assert np.allclose(surface.pose.translation, [0.36, 0.0, 0.025])
    pen = scene.pen("black")
    assert pen.length == pytest.approx(0.14) and pen.tip_length == pytest.approx(0.015)
    assert np.allclose(pen.pose.rotation[:, 2], [0.0, -1.0, 0.0])  # rpy (90, 90, 0): the body runs along -y
    assert np.allclose(pen.pose.rotation[:, 0], [0.0, 0.0, -1.0])  # and its x axis points down
    assert np.allclose(scene.camera.pose.rotation[:, 2], [0.0, 0.0, -1.0])  # looking down


def test_the_sphere_cap_is_a_closed_mesh_of_the_right_volume():
    vertices, triangles = sphere_cap_mesh(0.08, 0.04)
    edges = {}
    for a, b, c in triangles:
        for edge in ((a, b), (b, c), (c, a)):
            edges[tuple(sorted(edge))] = edges.get(tuple(sorted(edge)), 0) + 1
    assert set(edges.values()) == {2}  # every edge shared by two triangles: closed
    volume = sum(np.dot(vertices[a], np.cross(vertices[b], vertices[c])) for a, b, c in triangles) / 6
    exact = np.pi * 0.04**2 * (3 * 0.08 - 0.04) / 3
    assert volume == pytest.approx(exact, rel=0.02)  # outward-facing triangles, the cap's volume
    assert vertices[:, 2].max() == pytest.approx(0.04) and vertices[:, 2].min() == pytest.approx(0.0)
    mesh(vertices, triangles)


def test_bad_scenes_report_every_problem_with_its_place(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "scene: bad\n"
        "units: inch\n"
        "robot: {arm: ur5}\n"
        "objects:\n"
        "  - {name: table, box: [1, 1], pose: {xyz: [0, 0, 0]}}\n"
        "  - {name: table, sphere: {radius: -1}}\n"
        "  - {name: part, mesh: {file: nowhere.stl}, colour: red}\n"
        "  - {name: blob}\n"
    )
    with pytest.raises(LoadError) as info:
        load_scene(path)
    text = str(info.value)
    for expected in (
        ":2:8: units: expected m or mm, got 'inch'",
        ":3:14: robot.arm: unknown arm 'ur5'",
        ":5:24: objects[0].box: expected a list of 3 numbers",
        ":6:36: objects[1].sphere.radius: must be positive",
        ":6:12: objects[1]: a second object named 'table'",
        ":7:31: objects[2].mesh: mesh file not found: nowhere.stl",
        ":7:45: objects[2]: unknown key 'colour'",
        ":8:5: objects[3]: needs exactly one shape",
    ):
        assert expected in text, text
    assert len(info.value.problems) == 8


def test_an_unknown_scene_names_the_shipped_ones():
    with pytest.raises(LoadError, match="shipped: bend, box, cylinder, plate_nbc, plate_nbv, sphere_cap"):
        load_scene("teapot")


def test_the_grip_force_is_a_hand_e_force_checked_on_load(tmp_path):
    assert load_scene("cylinder").gripper_force == 60.0  # mjcf.GRIP_FORCE: MuJoCo's fingers press with it
    path = tmp_path / "grip.yaml"
    text = (Path(shokunin.scenes.__path__[0]) / "cylinder.yaml").read_text()
    path.write_text(text.replace("gripper: {opening: 50}", "gripper: {opening: 50, force_n: 25}"))
    assert load_scene(path).gripper_force == 25.0
    for force in ("10", "140", "strong"):
        path.write_text(text.replace("gripper: {opening: 50}", f"gripper: {{opening: 50, force_n: {force}}}"))
        with pytest.raises(LoadError, match="robot.gripper.force_n: "):
            load_scene(path)
    assert main(["validate", "draw", "--set", f"scene={path}"]) == 2
