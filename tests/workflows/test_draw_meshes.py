"""Drawing on a user's own mesh: a mesh copy of the cylinder, a bunny-like closed mesh, a robot's
head from example-robot-data (not closed); where the drawing goes (``origin: {towards}``); what a
scene's mesh must be, refused at load; and why a drawing that cannot be done cannot."""

import io
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pinocchio as pin
import pytest

from shokunin.actions.draw.mapping import drawing_origin
from shokunin.cell import Cell, check_cell
from shokunin.cli import main
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import SCENES
from shokunin.skills.geometry.meshes import cylinder_mesh, open3d_mesh

CYLINDER_LINE = "cylinder: {radius: 50, length: 50}, pose: {xyz: [360, 0, 25]}"
ROBOTS = Path(pin.__file__).parents[4] / "share" / "example-robot-data" / "robots"
G1_HEAD = ROBOTS / "g1_description" / "meshes" / "head_link.STL"  # 14 x 16 x 21 cm, open (not watertight)


def write_mesh(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> Path:
    mesh = open3d_mesh((vertices, triangles))
    mesh.compute_triangle_normals()
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    return path


def bunny_like(path: Path) -> Path:
    """A closed lump the size of a Stanford bunny scaled to about 10 cm (mm in the file): an
    ellipsoid body, a head bulging forward (+x) and up, a rounded back behind it."""
    sphere = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=40)
    directions = np.asarray(sphere.vertices)
    head = np.array([0.8, 0.0, 0.6])
    bump = 30.0 * np.exp(-(((1 - directions @ head) / 0.12) ** 2))
    points = directions * [60.0, 48.0, 45.0] + directions * bump[:, None]
    points[:, 2] -= points[:, 2].min()
    return write_mesh(path, points, np.asarray(sphere.triangles))


def scene_with_surface(folder: Path, surface: str, name: str = "scene.yaml") -> Path:
    """The shipped cylinder cell with another surface in the cylinder's place."""
    text = (SCENES / "cylinder.yaml").read_text()
    assert CYLINDER_LINE in text
    path = folder / name
    path.write_text(text.replace(CYLINDER_LINE, surface))
    return path


def draw(tmp_path, scene: Path, **params):
    spec = load_tree("draw", {"scene": str(scene), **params})
    check_cell(spec)
    result = run_tree(spec, resources=Cell.for_tree(spec), stream=io.StringIO(), timeout_s=600)
    return result


@pytest.mark.slow
def test_a_mesh_copy_of_the_cylinder_is_drawn_on_as_the_cylinder_is(tmp_path):
    vertices, triangles = cylinder_mesh(0.05, 0.05)
    write_mesh(tmp_path / "cylinder.stl", vertices * 1000, triangles)
    scene = scene_with_surface(tmp_path, "mesh: {file: cylinder.stl, scale: 0.001}, pose: {xyz: [360, 0, 25]}")
    result = draw(tmp_path, scene)
    assert result.status == "SUCCESS", result.message
    assert result.figures["coverage"] >= 0.95


@pytest.mark.slow
def test_a_bunny_like_mesh_is_drawn_on_its_back(tmp_path):
    bunny_like(tmp_path / "bunny.stl")
    scene = scene_with_surface(tmp_path, "mesh: {file: bunny.stl, scale: 0.001}, pose: {xyz: [360, 0, 0]}")
    result = draw(tmp_path, scene, size=0.03, origin={"towards": [-0.4, 0.0, 1.0]})
    assert result.status == "SUCCESS", result.message
    assert result.figures["coverage"] >= 0.95


@pytest.mark.slow
def test_a_robot_head_from_example_robot_data_open_and_not_made_here_is_drawn_on(tmp_path):
    shutil.copy(G1_HEAD, tmp_path / "head.stl")  # its frame 32.5 cm below the head: stood on the table
    scene = scene_with_surface(tmp_path, "mesh: {file: head.stl}, pose: {xyz: [360, 0, -325]}")
    assert not o3d.io.read_triangle_mesh(str(G1_HEAD)).is_watertight()
    result = draw(tmp_path, scene, size=0.03)
    assert result.status == "SUCCESS", result.message
    assert result.figures["coverage"] >= 0.95


def test_a_drawing_the_arm_cannot_make_says_which_leg_and_what_stopped_its_grasps(tmp_path):
    bunny_like(tmp_path / "bunny.stl")
    scene = scene_with_surface(tmp_path, "mesh: {file: bunny.stl, scale: 0.001}, pose: {xyz: [360, 0, 0]}")
    result = draw(tmp_path, scene)  # 60 mm round the top of a 10 cm lump: the hand meets it
    assert result.status == "FAILURE"
    assert "no common grasp for the black pen: at stroke 0 none of 42 grasps: " in result.message, result.message
    assert "touches" in result.message and "from pose" in result.message and "(grasp z" in result.message


def test_the_drawing_goes_where_the_surface_faces_the_direction_given():
    vertices, triangles = cylinder_mesh(0.05, 0.05)  # standing, centred at its frame
    surface = pin.SE3(np.eye(3), np.array([0.36, 0.0, 0.025]))
    placed = (vertices + surface.translation, triangles)
    assert drawing_origin([], placed, surface) == pytest.approx([0.36, 0.0, 0.05], abs=1e-6)  # the top
    assert drawing_origin({"towards": [1, 0, 0]}, placed, surface) == pytest.approx([0.41, 0.0, 0.025], abs=1e-3)
    turned = pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi / 2), surface.translation)  # its frame's x is the world's y
    assert drawing_origin({"towards": [1, 0, 0]}, placed, turned) == pytest.approx([0.36, 0.05, 0.025], abs=1e-3)
    assert drawing_origin([0.0, 0.0, 0.025], placed, surface) == pytest.approx([0.36, 0.0, 0.05])


@pytest.mark.parametrize(
    "origin,message",
    [
        ({"towards": [0, 0, 0]}, "origin's towards must be a direction [x, y, z], not zero"),
        ({"towards": [0, 1]}, "origin's towards must be a direction"),
        ({"toward": [0, 0, 1]}, "origin must be [], [x, y, z] m in the surface's frame or {towards: [x, y, z]}"),
        ([0, "a", 1], "origin must be [], [x, y, z]"),
    ],
)
def test_an_origin_that_is_neither_a_point_nor_a_direction_is_refused_at_load(origin, message):
    with pytest.raises(LoadError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_tree("draw", {"origin": origin})


def validate(*sets: str) -> int:
    return main(["validate", "draw", *[arg for s in sets for arg in ("--set", s)]])


def test_a_scene_or_mesh_that_is_missing_or_wrong_is_refused_at_load_with_its_place(tmp_path, capsys):
    assert validate(f"scene={tmp_path / 'none.yaml'}") == 2
    assert "no such scene file" in capsys.readouterr().out
    scene = scene_with_surface(tmp_path, "mesh: {file: gone.stl}, pose: {xyz: [360, 0, 25]}")
    assert validate(f"scene={scene}") == 2
    assert "scene.yaml:7:" in (out := capsys.readouterr().out) and "mesh file not found: gone.stl" in out
    (tmp_path / "cell").mkdir()
    outside = scene_with_surface(tmp_path / "cell", "mesh: {file: ../../../../etc/passwd}, pose: {xyz: [0, 0, 0]}")
    assert validate(f"scene={outside}") == 2
    assert "is outside the scene's folder" in capsys.readouterr().out
    shutil.copy("/etc/passwd", tmp_path / "passwd.stl")  # a file that says it is a mesh
    disguised = scene_with_surface(tmp_path, "mesh: {file: passwd.stl}, pose: {xyz: [0, 0, 0]}", "disguised.yaml")
    assert validate(f"scene={disguised}") == 2
    out = capsys.readouterr().out
    assert "passwd.stl: no triangles could be read from it" in out and "root:x:" not in out
    bunny_like(tmp_path / "bunny.stl")  # in millimetres, read as metres: 14 m across
    in_mm = scene_with_surface(tmp_path, "mesh: {file: bunny.stl}, pose: {xyz: [360, 0, 0]}", "mm.yaml")
    assert validate(f"scene={in_mm}") == 2
    assert "m at scale 1; a cell holds an object 0–5 m across: give its units with scale 0.001" in (
        capsys.readouterr().out
    )


def test_a_method_that_unfolds_the_surface_refuses_a_mesh_it_cannot_unfold_at_load(tmp_path, capsys):
    fin = np.array([[0, 0, 0], [60, 0, 0], [0, 60, 0], [0, 0, 60], [0, -60, 0]], float)  # three faces on one edge
    write_mesh(tmp_path / "fins.stl", fin, np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]]))
    scene = scene_with_surface(tmp_path, "mesh: {file: fins.stl, scale: 0.001}, pose: {xyz: [360, 0, 25]}")
    assert validate(f"scene={scene}", "method=SI") == 2
    assert "SI unfolds the surface, but surface's mesh is not edge-manifold" in capsys.readouterr().out
    assert validate(f"scene={scene}", "method=EI-P") == 0  # a local method maps onto it
