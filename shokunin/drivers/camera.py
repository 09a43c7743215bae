"""The simulated depth camera: a structured-light scanner's point cloud of the true scene.

Bus interface (device ``camera``; docs/bus.md):

- ``capture`` ``{}`` → a binary reply: the payload is the cloud, ``count`` × 3 little-endian
  float32 (x, y, z in metres, camera frame: z along the optical axis, x right, y down), and the
  attachment the JSON fields ``{"ok": true, "count": n, "encoding": "float32-le xyz",
  "frame": "camera", "width": px, "height": px, "t": s, "capture": n}``. Errors come back as
  ordinary JSON error replies.
- state at 5 Hz: ``{"captures": n}``.

Each capture ray casts (Open3D) every pixel of the scene's camera (1032 × 772 by default)
against the true world: the objects at their true poses, the pens (the held one in the hand),
and the robot's links at its current configuration, so the arm and what it holds occlude what
lies behind them. Like a PhoXi scanner, it returns no point where the surface is seen at a
grazing angle (over 80° from the ray) or at random (0.5 %), depth noise of 0.2 mm (1σ), and a
few outliers (0.1 %) scattered along their rays by up to 5 cm.

Faults (``shokunin.faults``; ``count`` or ``capture`` is the n-th capture): ``occlusion`` puts an
opaque disc of ``radius`` on the line of sight, 15 cm in front of ``target`` (a world point; by
default the held pen's tip, or the drawing surface's centre) for that capture; ``noise`` raises
the depth noise to ``sigma_m`` and the outliers to ``outliers`` for ``captures`` captures;
``drop`` fails that capture (no pattern decoded).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import open3d as o3d
import pinocchio as pin

from ..bus import Binary, CommandError, DriverEndpoint
from ..faults import Fault, FaultPlan
from ..scene import Camera, Shape, sphere_cap_mesh
from .arm import SimArm
from .world import TrueWorld

GRAZING_DEG = 80.0
MISSING = 0.005
DEPTH_SIGMA = 0.0002  # m
OUTLIERS = 0.001
OUTLIER_SPAN = 0.05  # m
OCCLUDER_STANDOFF = 0.15  # m in front of the target


def _legacy(mesh: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int64)


def shape_mesh(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (shape frame) and triangles of a scene shape."""
    size = shape.size
    if shape.kind == "box":
        mesh = o3d.geometry.TriangleMesh.create_box(size["x"], size["y"], size["z"])
        vertices, triangles = _legacy(mesh)
        return vertices - np.array([size["x"], size["y"], size["z"]]) / 2, triangles
    if shape.kind == "cylinder":
        return _legacy(o3d.geometry.TriangleMesh.create_cylinder(size["radius"], size["length"], resolution=96))
    if shape.kind == "sphere":
        return _legacy(o3d.geometry.TriangleMesh.create_sphere(size["radius"], resolution=48))
    if shape.kind == "sphere_cap":
        return sphere_cap_mesh(size["radius"], size["height"], rings=32, segments=96)
    vertices, triangles = _legacy(o3d.io.read_triangle_mesh(str(size["file"])))
    return vertices * size["scale"], triangles


def pen_mesh(length: float, radius: float, tip_length: float) -> tuple[np.ndarray, np.ndarray]:
    """A pen in its frame: the cone's apex at the origin (the tip), the body along +z."""
    cone_v, cone_t = _legacy(o3d.geometry.TriangleMesh.create_cone(radius, max(tip_length, 1e-4), resolution=32))
    cone_v = cone_v * [1.0, -1.0, -1.0] + [0.0, 0.0, tip_length]  # turned about x: apex at z = 0
    body = length - tip_length
    body_v, body_t = _legacy(o3d.geometry.TriangleMesh.create_cylinder(radius, body, resolution=32))
    body_v = body_v + [0.0, 0.0, tip_length + body / 2]
    return np.vstack([cone_v, body_v]), np.vstack([cone_t, body_t + len(cone_v)])


def _placed(mesh: tuple[np.ndarray, np.ndarray], pose: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    vertices, triangles = mesh
    return vertices @ pose.rotation.T + pose.translation, triangles


class SimCamera:
    def __init__(self, session, arm: SimArm, world: TrueWorld, camera: Camera, cell: str = "sim", seed: int = 0,
                 faults: FaultPlan | None = None):  # fmt: skip
        self.arm, self.world, self.camera = arm, world, camera
        self.faults = faults if faults is not None else FaultPlan()
        self.rng = np.random.default_rng(seed)
        self.captures = 0
        self.noisy: tuple[Fault, int] | None = None  # a noise fault and the last capture it covers
        robot = arm.robot
        self.model, self.geometry = robot.model, robot.geometry
        self.data, self.geometry_data = robot.model.createData(), pin.GeometryData(robot.geometry)
        self.link_meshes = [self._link_mesh(g) for g in robot.geometry.geometryObjects]
        self.pen_meshes = {pen.name: pen_mesh(pen.length, pen.radius, pen.tip_length) for pen in world.scene.pens}
        self.object_meshes = {obj.name: shape_mesh(obj.shape) for obj in world.scene.objects}
        self._capture_lock = threading.Lock()
        self._running = True
        self.endpoint = DriverEndpoint(session, "camera", {"capture": self._capture}, cell=cell, faults=faults)
        self._thread = threading.Thread(target=self._loop, name="sim-camera", daemon=True)
        self._thread.start()

    @staticmethod
    def _link_mesh(geom: pin.GeometryObject) -> tuple[np.ndarray, np.ndarray]:
        if geom.meshPath.lower().endswith((".stl", ".obj", ".ply", ".dae", ".off")):
            vertices, triangles = _legacy(o3d.io.read_triangle_mesh(geom.meshPath))
            return vertices * geom.meshScale, triangles
        size = geom.geometry.halfSide * 2  # the gripper's boxes
        return shape_mesh(Shape("box", dict(zip("xyz", size))))

    def _meshes(self, occluder: np.ndarray | None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every mesh of the true scene now, in world coordinates."""
        with self.arm._lock:
            q = self.arm.q.copy()
        pin.framesForwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data)
        meshes = [_placed(mesh, pose) for mesh, pose in zip(self.link_meshes, self.geometry_data.oMg)]
        meshes += [_placed(self.object_meshes[name], obj.pose) for name, obj in self.world.objects.items()]
        tcp = self.data.oMf[self.arm.robot.frames["tcp"]]
        meshes += [_placed(mesh, self.world.pose(name, tcp)) for name, mesh in self.pen_meshes.items()]
        if occluder is not None:
            meshes.append(occluder)
        return meshes

    def _occluder(self, fault: Fault) -> tuple[np.ndarray, np.ndarray]:
        """A thin opaque disc across the line of sight to the fault's target."""
        target = np.array(fault.params["target"]) if fault.params["target"] else self._default_target()
        sight = self.camera.pose.translation - target
        sight /= np.linalg.norm(sight)
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(z, sight)
        angle = np.arccos(np.clip(z @ sight, -1.0, 1.0))
        rotation = pin.exp3(axis / np.linalg.norm(axis) * angle) if np.linalg.norm(axis) > 1e-9 else (np.eye(3) if sight[2] > 0 else pin.utils.rotate("x", np.pi))
        disc = shape_mesh(Shape("cylinder", {"radius": fault.params["radius"], "length": 0.001}))
        return _placed(disc, pin.SE3(rotation, target + sight * OCCLUDER_STANDOFF))

    def _default_target(self) -> np.ndarray:
        with self.world.lock:
            held, in_hand = self.world.held, self.world.in_hand
        if held is not None:
            with self.arm._lock:
                return (self.arm.robot.fk(self.arm.q) * in_hand).translation
        surface = self.world.surface
        return surface.pose.translation if surface is not None else np.zeros(3)

    def _capture(self, request: dict[str, Any]) -> Binary:
        with self._capture_lock:
            self.captures += 1
            occlusion = None
            for fault in self.faults.fire("camera", self.arm.sim_time, self.captures):
                self.endpoint.publish("fault", {"driver": "camera", **fault.event()})
                if fault.kind == "drop":
                    raise CommandError("no pattern decoded: frame dropped (injected fault 'drop')")
                if fault.kind == "occlusion":
                    occlusion = fault
                if fault.kind == "noise":
                    self.noisy = (fault, self.captures + int(fault.params["captures"]) - 1)
            noise = self.noisy[0] if self.noisy is not None and self.captures <= self.noisy[1] else None
            points = self.cloud(self._occluder(occlusion) if occlusion is not None else None,
                                noise.params["sigma_m"] if noise else DEPTH_SIGMA, noise.params["outliers"] if noise else OUTLIERS)  # fmt: skip
            fields = {"count": len(points), "encoding": "float32-le xyz", "frame": "camera", "width": self.camera.width,
                      "height": self.camera.height, "t": round(self.arm.sim_time, 6), "capture": self.captures}  # fmt: skip
            return Binary(points.astype("<f4").tobytes(), fields)

    def cloud(self, occluder=None, depth_sigma: float = DEPTH_SIGMA, outliers: float = OUTLIERS) -> np.ndarray:
        """The points seen now (camera frame, m), ``count`` × 3."""
        scene = o3d.t.geometry.RaycastingScene()
        for vertices, triangles in self._meshes(occluder):
            scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
        cam = self.camera
        intrinsic = o3d.core.Tensor([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
        extrinsic = o3d.core.Tensor(cam.pose.inverse().homogeneous)
        rays = scene.create_rays_pinhole(intrinsic, extrinsic, cam.width, cam.height)
        hits = scene.cast_rays(rays)
        rays = rays.numpy().reshape(-1, 6)  # float32
        t_hit = hits["t_hit"].numpy().reshape(-1)
        lengths = np.sqrt(np.einsum("ij,ij->i", rays[:, 3:], rays[:, 3:]))
        cosines = np.abs(np.einsum("ij,ij->i", hits["primitive_normals"].numpy().reshape(-1, 3), rays[:, 3:])) / lengths
        kept = np.isfinite(t_hit) & (cosines > np.cos(np.radians(GRAZING_DEG)))
        kept &= self.rng.random(len(t_hit), dtype=np.float32) > MISSING
        directions = rays[kept, 3:] / lengths[kept, None]
        depth = t_hit[kept].astype(np.float64) * lengths[kept]  # t_hit is in units of the ray's length
        depth += self.rng.normal(0.0, depth_sigma, len(depth))
        stray = self.rng.random(len(depth)) < outliers
        depth[stray] += self.rng.uniform(-OUTLIER_SPAN, OUTLIER_SPAN, int(stray.sum()))
        world = rays[kept, :3] + directions * depth[:, None]
        return (world - cam.pose.translation) @ cam.pose.rotation  # into the camera frame

    def _loop(self) -> None:
        while self._running:
            self.endpoint.publish("state", {"captures": self.captures})
            time.sleep(0.2)

    def close(self) -> None:
        self._running = False
        self._thread.join(1.0)
        self.endpoint.close()


def points_from_reply(reply: dict[str, Any]) -> np.ndarray:
    """The cloud of a ``capture`` reply (as :meth:`BusClient.request` returns it), count × 3."""
    if reply.get("encoding") != "float32-le xyz":
        raise ValueError(f"unknown cloud encoding {reply.get('encoding')!r}")
    points = np.frombuffer(reply["data"], dtype="<f4").reshape(-1, 3)
    if len(points) != reply["count"]:
        raise ValueError(f"the reply says {reply['count']} points but carries {len(points)}")
    return points.astype(np.float64)

