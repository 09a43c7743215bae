"""A structured-light scanner on the one camera model and ray caster: what the simulated camera
driver returns, and the drawing surfaces' raw point clouds (seen by a PhoXi M).

Its camera (:class:`~shokunin.skills.geometry.camera.Camera`: pose world_T_camera, z along the
optical axis, x right, y down) casts Open3D's pinhole rays (unit depth, float32) at the meshes
(:func:`~shokunin.skills.geometry.raycast.raycast`); of the first hits it returns no point where
the surface is seen at a grazing angle or at random, and adds depth noise along the rays and a
few outliers scattered along them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.meshes import Mesh, drawing_surface
from shokunin.skills.geometry.raycast import raycast

pin = lazy.load("pinocchio")

PHOXI_M = (1032, 772, 1100.0, 1100.0, 516.0, 386.0)  # a PhoXi M's width, height, fx, fy, cx, cy (pixels)


@dataclass(frozen=True)
class Scanner:
    """A structured-light scanner: its ``camera`` and what it returns from a surface."""

    camera: Camera
    grazing_deg: float = 80.0  # no point where a surface is seen further than this off its normal
    missing: float = 0.005  # share of points lost at random
    depth_sigma: float = 0.0002  # m, 1σ along the ray
    outliers: float = 0.001  # share of points scattered along their rays
    outlier_span: float = 0.05  # m

    def scan(
        self,
        meshes: list[Mesh],
        rng: np.random.Generator,
        depth_sigma: float | None = None,
        outliers: float | None = None,
    ) -> np.ndarray:
        """The points seen (camera frame, m), n × 3: every pixel ray cast against ``meshes`` (world)."""
        hits = raycast(meshes, self.camera, unit=False)  # t is the depth along the optical axis
        directions = hits.rays[:, 3:]  # float32, as cast
        lengths = np.sqrt(np.einsum("ij,ij->i", directions, directions))
        cosines = np.abs(np.einsum("ij,ij->i", hits.normals, directions)) / lengths
        kept = cosines > np.cos(np.radians(self.grazing_deg))
        kept &= (rng.random(self.camera.width * self.camera.height, dtype=np.float32) > self.missing)[hits.pixels]
        directions = directions[kept] / lengths[kept, None]
        depth = hits.t[kept] * lengths[kept]  # along the ray
        depth += rng.normal(0.0, self.depth_sigma if depth_sigma is None else depth_sigma, len(depth))
        stray = rng.random(len(depth)) < (self.outliers if outliers is None else outliers)
        depth[stray] += rng.uniform(-self.outlier_span, self.outlier_span, int(stray.sum()))
        return self.camera.to_camera(hits.rays[kept, :3] + directions * depth[:, None])


def surface_cloud(name: str, seed: int = 0, distance: float = 0.5) -> np.ndarray:
    """A simulated scanner's point cloud (world frame) of a drawing surface seen from ``distance``
    above its top, without the table: what a raw point-cloud surface looks like."""
    vertices, triangles = drawing_surface(name)
    top = vertices[:, 2].max()
    camera = Camera(*PHOXI_M, pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.0, 0.0, top + distance])))
    return camera.to_world(Scanner(camera, outliers=0.0).scan([(vertices, triangles)], np.random.default_rng(seed)))
