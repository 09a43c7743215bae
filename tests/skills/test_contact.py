"""The F/T sensor's contact model on triangle meshes: the same distances and normals as the
primitive they copy, the side of an open patch from its winding, and a draw's wrench alike."""

import numpy as np
import pytest

from shokunin.skills.geometry.contact import MeshSurface, signed_distance, surface_distance
from shokunin.skills.geometry.meshes import box_mesh, cylinder_mesh

RADIUS, LENGTH = 0.05, 0.05


def test_a_mesh_copy_of_the_cylinder_gives_the_primitives_distance_and_normal():
    mesh = MeshSurface(cylinder_mesh(RADIUS, LENGTH, resolution=192))
    rng = np.random.default_rng(3)
    for _ in range(200):
        angle, z = rng.uniform(0, 2 * np.pi), rng.uniform(-0.02, 0.02)
        depth = rng.uniform(-0.003, 0.003)  # pressed in (negative) or just above
        point = np.array([(RADIUS + depth) * np.cos(angle), (RADIUS + depth) * np.sin(angle), z])
        expected, normal = signed_distance("cylinder", {"radius": RADIUS, "length": LENGTH}, point)
        distance, mesh_normal = mesh.signed_distance(point)
        assert distance == pytest.approx(expected, abs=1e-5)  # the chords' sagitta: 7 µm at 192 segments
        assert np.degrees(np.arccos(np.clip(mesh_normal @ normal, -1, 1))) < 1.0
    top = mesh.signed_distance(np.array([0.01, 0.0, LENGTH / 2 - 0.001]))
    assert top[0] == pytest.approx(-0.001, abs=1e-6) and top[1] @ [0, 0, 1] > 0.999


def test_an_open_patch_is_outside_on_the_side_its_winding_faces():
    square = (np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], float), np.array([[0, 1, 2], [0, 2, 3]]))
    patch = MeshSurface(square)
    above, normal = patch.signed_distance(np.array([0.05, 0.05, 0.002]))
    below, _ = patch.signed_distance(np.array([0.05, 0.05, -0.002]))
    assert above == pytest.approx(0.002, abs=1e-7) and below == pytest.approx(-0.002, abs=1e-7)
    assert normal == pytest.approx([0, 0, 1])
    beside, _ = patch.signed_distance(np.array([0.13, 0.05, 0.0]))  # off its edge: 30 mm away, not inside
    assert beside == pytest.approx(0.03, abs=1e-6)


def test_a_mesh_file_is_read_and_scaled(tmp_path):
    import open3d as o3d

    from shokunin.skills.geometry.meshes import open3d_mesh

    vertices, triangles = box_mesh(100, 100, 100)  # millimetres in the file
    mesh = open3d_mesh((vertices, triangles))
    mesh.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(tmp_path / "box.stl"), mesh)
    distance = surface_distance("mesh", {"file": tmp_path / "box.stl", "scale": 0.001})
    depth, normal = distance(np.array([0.0, 0.0, 0.049]))
    assert depth == pytest.approx(-0.001, abs=1e-6) and normal @ [0, 0, 1] > 0.99
    _, near_edge = distance(np.array([0.048, 0.048, 0.049]))  # its 8 corners' normals are not averaged over the edges
    assert near_edge == pytest.approx([0, 0, 1], abs=1e-9)


def test_a_kind_with_no_model_is_refused_when_the_model_is_made():
    with pytest.raises(ValueError, match="no contact model for 'torus'"):
        surface_distance("torus", {})
