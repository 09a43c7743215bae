"""The pinhole camera model of both cells: the draw cell's structured-light scanner (the scene's
``camera``, the simulated camera driver through :class:`~shokunin.skills.geometry.meshes.Scanner`)
and the scan cell's depth cameras (:mod:`shokunin.skills.scan`), and what perception needs of them.

Convention: ``pose`` is a ``pin.SE3``, **world_T_camera**; in the camera frame z runs along the
optical axis (forward), x right and y down in the image. Pixel (u, v) — column u of ``width``,
row v of ``height`` — spans [u, u + 1) × [v, v + 1); a point (x, y, z) of the camera frame lands at
u = fx x / z + cx, v = fy y / z + cy. Rays go through pixel centres (u + ½, v + ½), row by row
(pixel index v · width + u). The camera sees between ``near`` and ``far`` along its optical axis
(the depth z; by default everything in front of it).

A scene's camera gives its intrinsics (fx, fy, cx, cy in pixels); the scan code's cameras are made
from a horizontal field of view (:meth:`Camera.from_fov`: square pixels, the principal point at the
image's centre). :func:`look_at` poses a camera at an eye looking at a target.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.transforms import in_frame, rigid, rotated, transformed

pin = lazy.load("pinocchio")

UP = np.array([0.0, 0.0, 1.0])  # world up, for look_at
UP.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera: ``width`` × ``height`` pixels, focal lengths ``fx``, ``fy`` and principal
    point ``cx``, ``cy`` in pixels, ``pose`` world_T_camera (module docstring), hits counted
    between ``near`` and ``far`` m along the optical axis."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pose: pin.SE3 = field(default_factory=lambda: pin.SE3.Identity())
    near: float = 0.0  # m
    far: float = np.inf  # m

    def __post_init__(self):
        rigid(self.pose, "camera pose")
        if int(self.width) != self.width or int(self.height) != self.height or min(self.width, self.height) < 1:
            raise ValueError(f"a camera is at least 1 × 1 whole pixels, got {self.width} × {self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"a camera's focal lengths are positive pixels, got {self.fx}, {self.fy}")
        if not 0.0 <= self.near < self.far:
            raise ValueError(f"a camera's range needs 0 ≤ near < far, got {self.near}, {self.far}")

    @classmethod
    def from_fov(
        cls,
        pose: pin.SE3,
        width: int = 200,
        height: int = 150,
        fov: float = np.radians(40.0),
        near: float = 0.05,
        far: float = 2.0,
    ) -> Camera:
        """A camera of horizontal field of view ``fov`` (rad), square pixels and the principal
        point at the image's centre (the scan cell's depth cameras)."""
        if not 0.0 < fov < np.pi:
            raise ValueError(f"a camera's field of view is in (0, π) rad, got {fov}")
        focal = width / 2 / np.tan(fov / 2)
        return cls(width, height, focal, focal, width / 2, height / 2, pose, near, far)

    @property
    def fov(self) -> float:
        """The horizontal field of view (rad)."""
        return float(np.arctan(self.cx / self.fx) + np.arctan((self.width - self.cx) / self.fx))

    @property
    def intrinsic_matrix(self) -> np.ndarray:
        """K, 3 × 3."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def at(self, pose: pin.SE3) -> Camera:
        """The same camera at another pose."""
        return dataclasses.replace(self, pose=pose)

    def resized(self, width: int, height: int) -> Camera:
        """The camera with ``width`` × ``height`` pixels over the same view (the intrinsics scaled)."""
        sx, sy = width / self.width, height / self.height
        return dataclasses.replace(
            self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy, cx=self.cx * sx, cy=self.cy * sy
        )

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (n × 3) in the world."""
        return transformed(points, self.pose)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (n × 3) in the camera frame."""
        return in_frame(points, self.pose)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (n × 3) as image coordinates (n × 2: u right, v down, in pixels; a pixel's
        centre at half-integers) and their depths along the optical axis (n,)."""
        local = self.to_camera(_points(points))
        z = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack([self.fx * local[:, 0] / z + self.cx, self.fy * local[:, 1] / z + self.cy])
        return uv, z

    def sees(self, points: np.ndarray) -> np.ndarray:
        """Which ``points`` (world, n × 3) lie inside the view frustum, within range: bool (n,)."""
        local = self.to_camera(_points(points))
        z = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = self.fx * local[:, 0] / z, self.fy * local[:, 1] / z  # from the principal point
        inside = (-self.cx <= u) & (u <= self.width - self.cx) & (-self.cy <= v) & (v <= self.height - self.cy)
        return (self.near <= z) & (z <= self.far) & inside

    def image_margins(self, points: np.ndarray) -> np.ndarray:
        """How far inside the image's edges each of ``points`` (world) lies: the least of its
        distances to the four planes through the camera and an image edge, over its distance from
        the camera (about the sine of an angle; below 0 outside the image) — smooth, for optimisers."""
        local = self.to_camera(_points(points))
        x, y, z = local.T
        margin = np.minimum.reduce(
            [
                x + z * (self.cx / self.fx),
                z * ((self.width - self.cx) / self.fx) - x,
                y + z * (self.cy / self.fy),
                z * ((self.height - self.cy) / self.fy) - y,
            ]
        )
        return margin / np.maximum(np.linalg.norm(local, axis=1), 1e-12)

    def rays(self, unit: bool = True) -> np.ndarray:
        """Each pixel's ray through its centre, row by row: origin and direction (world), n × 6.
        Unit directions (float64), so that a hit's ray parameter is its distance; or, with
        ``unit=False``, Open3D's pinhole rays (``RaycastingScene.create_rays_pinhole``, float32),
        each direction of unit depth along the optical axis, so that the parameter is the depth."""
        if not unit:
            import open3d as o3d

            rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
                o3d.core.Tensor(self.intrinsic_matrix),
                o3d.core.Tensor(self.pose.inverse().homogeneous),
                int(self.width),
                int(self.height),
            )
            return rays.numpy().reshape(-1, 6)
        local = _pixel_directions(int(self.width), int(self.height), self.fx, self.fy, self.cx, self.cy)
        directions = rotated(local, self.pose.rotation)
        return np.column_stack([np.broadcast_to(self.pose.translation, directions.shape), directions])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = UP) -> pin.SE3:
    """The pose (world_T_camera) of a camera at ``eye`` looking at ``target``, ``up`` up in its
    image (another axis is taken when ``up`` is along the line of sight)."""
    eye, target = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError(f"a camera cannot look at its own position {eye}")
    z /= np.linalg.norm(z)
    for candidate in (np.asarray(up, dtype=float), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        down = -(candidate - (candidate @ z) * z)
        if np.linalg.norm(down) > 1e-6 * max(np.linalg.norm(candidate), 1e-12):
            break
    y = down / np.linalg.norm(down)
    return pin.SE3(np.column_stack([np.cross(y, z), y, z]), eye.copy())


@lru_cache(maxsize=8)
def _pixel_directions(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Unit directions (camera frame) through the pixels' centres, row by row; read-only."""
    u, v = np.meshgrid(np.arange(width) + 0.5 - cx, np.arange(height) + 0.5 - cy)
    directions = np.column_stack([u.ravel() / fx, v.ravel() / fy, np.ones(u.size)])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    directions.flags.writeable = False
    return directions


def _points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be k × 3, got shape {points.shape}")
    return points
