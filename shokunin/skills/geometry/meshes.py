"""Triangle meshes of the cell's shapes, of the robot and of the thesis's drawing surfaces, placed
in the world, and as Open3D sees them (its meshes, its ray-casting scenes).

A mesh is a pair ``(vertices n × 3, triangles m × 3)`` in metres. The drawing surfaces follow
Table 3.2 of the thesis: a 100 mm cube, a cylinder lying on its side (radius 50 mm, 100 mm long,
its upper half: 100 × 100 × 50 mm), a hemisphere (radius 50 mm: 100 × 100 × 50 mm), and a
non-convex helmet (166 × 199 × 72 mm, a dome with a groove along its crown).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.transforms import transformed

o3d = lazy.load("open3d")
pin = lazy.load("pinocchio")

Mesh = tuple[np.ndarray, np.ndarray]


def _legacy(mesh: o3d.geometry.TriangleMesh) -> Mesh:
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int64)


def as_mesh(mesh: Mesh | o3d.geometry.TriangleMesh) -> Mesh:
    """A mesh as a ``(vertices, triangles)`` pair, whether it is one or an Open3D (legacy) mesh."""
    return _legacy(mesh) if isinstance(mesh, o3d.geometry.TriangleMesh) else mesh


def open3d_mesh(mesh: Mesh) -> o3d.geometry.TriangleMesh:
    """The mesh as an Open3D (legacy) triangle mesh, for its algorithms."""
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh[0]), o3d.utility.Vector3iVector(mesh[1]))


def raycasting_scene(meshes: list[Mesh]) -> o3d.t.geometry.RaycastingScene:
    """An Open3D ray-casting scene of the meshes (world frame): rays, closest points."""
    scene = o3d.t.geometry.RaycastingScene()
    for vertices, triangles in meshes:
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
    return scene


def read_mesh(path) -> Mesh:
    """A triangle mesh file (STL, OBJ, PLY, OFF, …) as read by Open3D, its coincident vertices
    made one: an STL file repeats every triangle's corners, and a mesh whose triangles share no
    vertex has no neighbours to unfold over or to smooth a normal across."""
    mesh = o3d.io.read_triangle_mesh(str(path))
    mesh.remove_duplicated_vertices()
    return _legacy(mesh)


def box_mesh(x: float, y: float, z: float) -> Mesh:
    """A box centred at the origin."""
    vertices, triangles = _legacy(o3d.geometry.TriangleMesh.create_box(x, y, z))
    return vertices - np.array([x, y, z]) / 2, triangles


def cylinder_mesh(radius: float, length: float, resolution: int = 96) -> Mesh:
    """A closed cylinder along z, centred at the origin."""
    return _legacy(o3d.geometry.TriangleMesh.create_cylinder(radius, length, resolution=resolution))


def tube_mesh(points: np.ndarray, radius: float, every: int = 1, sides: int = 6) -> Mesh:
    """A closed-ended tube of ``radius`` around a polyline: a wire. Its rings stand at every
    ``every``-th point (and the last), ``sides`` vertices round."""
    centres = points[::every] if (len(points) - 1) % every == 0 else np.vstack([points[::every], points[-1:]])
    tangents = np.gradient(centres, axis=0)
    tangents /= np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-12)
    rings = []
    angles = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    for centre, tangent in zip(centres, tangents):
        helper = np.array([1.0, 0.0, 0.0]) if abs(tangent[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(tangent, helper)
        u /= np.linalg.norm(u)
        v = np.cross(tangent, u)
        rings.append(centre + radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v))
    vertices = np.vstack(rings + [centres[:1], centres[-1:]])
    triangles = []
    for i in range(len(centres) - 1):
        for j in range(sides):
            a, b = i * sides + j, i * sides + (j + 1) % sides
            triangles += [(a, b, a + sides), (b, b + sides, a + sides)]
    first, last = len(vertices) - 2, len(vertices) - 1
    end = (len(centres) - 1) * sides
    for j in range(sides):
        triangles += [(first, (j + 1) % sides, j), (last, end + j, end + (j + 1) % sides)]
    return vertices, np.array(triangles)


def sphere_mesh(radius: float, resolution: int = 48) -> Mesh:
    return _legacy(o3d.geometry.TriangleMesh.create_sphere(radius, resolution=resolution))


def sphere_cap_mesh(radius: float, height: float, rings: int = 16, segments: int = 48) -> Mesh:
    """Vertices and triangles of a closed spherical cap: its base disk at z = 0, its top at z = height."""
    centre_z = height - radius
    base_angle = np.arccos(np.clip(-centre_z / radius, -1.0, 1.0))  # polar angle of the base rim
    vertices = [[0.0, 0.0, height]]
    for ring in range(1, rings + 1):
        polar = base_angle * ring / rings
        for k in range(segments):
            azimuth = 2 * np.pi * k / segments
            vertices.append(
                [
                    radius * np.sin(polar) * np.cos(azimuth),
                    radius * np.sin(polar) * np.sin(azimuth),
                    centre_z + radius * np.cos(polar),
                ]
            )
    vertices.append([0.0, 0.0, 0.0])  # base centre
    triangles = [[0, 1 + k, 1 + (k + 1) % segments] for k in range(segments)]
    for ring in range(rings - 1):
        a, b = 1 + ring * segments, 1 + (ring + 1) * segments
        for k in range(segments):
            k1 = (k + 1) % segments
            triangles += [[a + k, b + k, b + k1], [a + k, b + k1, a + k1]]
    rim, base = 1 + (rings - 1) * segments, len(vertices) - 1
    triangles += [[base, rim + (k + 1) % segments, rim + k] for k in range(segments)]
    return np.array(vertices), np.array(triangles)


class Shape(Protocol):
    """A scene's shape, as :class:`shokunin.scene.Shape` is: its ``kind`` and its ``size``."""

    kind: str  # box, cylinder, sphere, sphere_cap or mesh
    size: dict[str, Any]  # m: box {x, y, z}; cylinder {radius, length}; sphere {radius};
    # sphere_cap {radius, height}; mesh {file, scale}


def shape_mesh(shape: Shape) -> Mesh:
    """The mesh of a scene shape, in its frame (the one the camera sees, the perception models and
    the drawing surface are built from)."""
    size = shape.size
    if shape.kind == "box":
        return box_mesh(size["x"], size["y"], size["z"])
    if shape.kind == "cylinder":
        return cylinder_mesh(size["radius"], size["length"])
    if shape.kind == "sphere":
        return sphere_mesh(size["radius"])
    if shape.kind == "sphere_cap":
        return sphere_cap_mesh(size["radius"], size["height"], rings=32, segments=96)
    vertices, triangles = read_mesh(size["file"])
    return vertices * size["scale"], triangles


def pen_mesh(length: float, radius: float, tip_length: float) -> Mesh:
    """A pen in its frame: the cone's apex at the origin (the tip), the body along +z."""
    cone_v, cone_t = _legacy(o3d.geometry.TriangleMesh.create_cone(radius, max(tip_length, 1e-4), resolution=32))
    cone_v = cone_v * [1.0, -1.0, -1.0] + [0.0, 0.0, tip_length]  # turned about x: apex at z = 0
    body = length - tip_length
    body_v, body_t = cylinder_mesh(radius, body, resolution=32)
    body_v = body_v + [0.0, 0.0, tip_length + body / 2]
    return np.vstack([cone_v, body_v]), np.vstack([cone_t, body_t + len(cone_v)])


def grid_surface(height, x_range, y_range, step: float) -> Mesh:
    """The closed solid under ``z = height(x, y) >= 0`` over a rectangle (where ``height`` is
    NaN there is no solid): its top as a regular grid of ``step``, a flat bottom at z = 0, and walls."""
    xs = np.arange(x_range[0], x_range[1] + step / 2, step)
    ys = np.arange(y_range[0], y_range[1] + step / 2, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gz = np.nan_to_num(height(gx, gy), nan=0.0).clip(min=0.0)
    nx, ny = gz.shape
    top = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    bottom = top * [1.0, 1.0, 0.0]
    index = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    quads = np.column_stack([a, b, c, d])
    top_tris = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    n = nx * ny
    bottom_tris = top_tris[:, ::-1] + n
    rim = np.concatenate([index[:, 0], index[-1, 1:], index[-2::-1, -1], index[0, -2:0:-1]])
    nxt = np.roll(rim, -1)
    walls = np.vstack([np.column_stack([rim, rim + n, nxt]), np.column_stack([nxt, rim + n, nxt + n])])
    mesh = open3d_mesh((np.vstack([top, bottom]), np.vstack([top_tris, bottom_tris, walls])))
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    return _legacy(mesh)


def drawing_surface(name: str) -> Mesh:
    """The thesis's test surfaces (Table 3.2), resting on z = 0, centred on the z axis."""
    if name == "box":
        vertices, triangles = box_mesh(0.1, 0.1, 0.1)
        return vertices + [0.0, 0.0, 0.05], triangles
    if name == "cylinder":  # lying along x, its upper half
        r = 0.05
        return grid_surface(lambda x, y: np.sqrt(np.maximum(r**2 - y**2, 0.0)), (-0.05, 0.05), (-r, r), 0.001)
    if name == "sphere":
        r = 0.05
        return grid_surface(lambda x, y: np.sqrt(np.maximum(r**2 - x**2 - y**2, 0.0)), (-r, r), (-r, r), 0.001)
    if name == "helmet":  # a dome 166 × 199 × 72 mm with a 40 mm wide, 12 mm deep groove along its crown
        a, b, h = 0.083, 0.0995, 0.072

        def height(x, y):
            dome = h * np.sqrt(np.maximum(1.0 - (x / a) ** 2 - (y / b) ** 2, 0.0))
            groove = 0.012 * np.exp(-((x / 0.014) ** 2)) * (dome / h)
            return dome - groove

        return grid_surface(height, (-a, a), (-b, b), 0.002)
    raise ValueError(f"unknown drawing surface {name!r} (box, cylinder, sphere, helmet)")


SURFACES = ("box", "cylinder", "sphere", "helmet")


def placed(mesh: Mesh, pose: pin.SE3) -> Mesh:
    """The mesh (in its frame) placed at ``pose`` (world_T_frame)."""
    vertices, triangles = mesh
    return transformed(vertices, pose), triangles


FINGER_SIDES = {"hande_finger_left": 1.0, "hande_finger_right": -1.0}  # the gripper's fingers, and their side (tcp y)


class RobotMeshes:
    """A robot's link and gripper meshes (its visual-resolution URDF meshes, the gripper's boxes),
    placed for a configuration: what a camera sees of the robot, and what a self filter removes."""

    def __init__(self, robot):
        self.robot = robot
        self.data, self.geometry_data = robot.model.createData(), pin.GeometryData(robot.geometry)
        self.meshes = [self._mesh(geom) for geom in robot.geometry.geometryObjects]

    @staticmethod
    def _mesh(geom: pin.GeometryObject) -> Mesh:
        if geom.meshPath.lower().endswith((".stl", ".obj", ".ply", ".dae", ".off")):
            vertices, triangles = read_mesh(geom.meshPath)
            return vertices * geom.meshScale, triangles
        shape = geom.geometry  # a URDF's primitive, or the gripper's boxes
        if hasattr(shape, "halfLength"):
            return cylinder_mesh(shape.radius, 2 * shape.halfLength, resolution=24)
        if hasattr(shape, "radius"):
            return sphere_mesh(shape.radius, resolution=12)
        return box_mesh(*(2 * shape.halfSide))

    def poses(self, q: np.ndarray) -> list[pin.SE3]:
        """Where each mesh's frame lies in the world at configuration ``q``."""
        pin.framesForwardKinematics(self.robot.model, self.data, q)
        pin.updateGeometryPlacements(self.robot.model, self.data, self.robot.geometry, self.geometry_data)
        return list(self.geometry_data.oMg)

    def at(self, q: np.ndarray, opening: float | None = None) -> list[Mesh]:
        """The meshes in world coordinates at configuration ``q``; ``opening`` (m): the fingers
        where the gripper says they are (None: where the model has them, ``robot.opening``)."""
        poses = self.poses(q)
        if opening is not None:
            shift = (min(max(opening, 0.0), self.robot.gripper.max_opening) - self.robot.opening) / 2
            for k, geom in enumerate(self.robot.geometry.geometryObjects):
                side = FINGER_SIDES.get(geom.name)
                if side is not None and shift:
                    poses[k] = poses[k] * pin.SE3(np.eye(3), np.array([0.0, side * shift, 0.0]))
        return [placed(mesh, pose) for mesh, pose in zip(self.meshes, poses)]
