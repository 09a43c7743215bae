"""A structured-light scanner on the one camera model and ray caster: what the simulated camera
driver returns (the draw cell's and the scan cell's), the drawing surfaces' raw point clouds
(seen by a PhoXi M) and the scan skills' partial views.

Its camera (:class:`~shokunin.skills.geometry.camera.Camera`: pose world_T_camera, z along the
optical axis, x right, y down) casts Open3D's pinhole rays (unit depth, float32) at the meshes
(:func:`~shokunin.skills.geometry.raycast.raycast`). Of the first hits on an ordinary (matte)
surface it returns no point where the surface is seen at a grazing angle or at random, and adds
depth noise along the rays and a few outliers scattered along them. A surface with a
:class:`Material` (a scene object's ``material``) looks as that material does instead:
:data:`SHINY_METAL`, the thesis's plates (§4.6.1, Fig. 4.4), is seen only within ψ̄ of its
normal, loses points in specular patches and gains many more outliers.

What the rays hit (the renderer) and what the scanner makes of it (the sensor model,
:meth:`Scanner.sense`) are apart, so that MuJoCo's depth image
(:mod:`shokunin.engines.mujoco.camera`) goes through the same material model as the ray cast.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.meshes import Mesh, drawing_surface
from shokunin.skills.geometry.raycast import Hits, raycast
from shokunin.skills.geometry.transforms import unit

pin = lazy.load("pinocchio")

PHOXI_M = (1032, 772, 1100.0, 1100.0, 516.0, 386.0)  # a PhoXi M's width, height, fx, fy, cx, cy (pixels)


@dataclass(frozen=True)
class Material:
    """How a surface looks to the scanner when it is not matte: seen only where its normal (as a
    line) is within ``psi`` of the line of sight; a ``missing`` share of those points lost, in
    discs of ``patch_radius`` (specular holes; 0: one by one); ``outliers`` (a share of them) added
    up to ``outlier_span`` along their rays; Gaussian depth noise of σ ``noise`` along every ray."""

    psi: float  # rad, the visibility threshold ψ̄
    missing: float
    patch_radius: float  # m
    outliers: float
    outlier_span: float  # m
    noise: float  # m, 1σ

    def __post_init__(self):
        if not 0.0 <= self.psi <= np.pi / 2:
            raise ValueError(f"the visibility threshold ψ̄ is in [0, π/2] rad, got {self.psi}")
        for name, share in (("missing", self.missing), ("outliers", self.outliers)):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"{name} is a share in [0, 1], got {share}")
        if min(self.noise, self.patch_radius, self.outlier_span) < 0:
            raise ValueError(
                f"noise, patch_radius and outlier_span are ≥ 0 m, got {self.noise}, {self.patch_radius}, "
                f"{self.outlier_span}"
            )

    def seen(self, points: np.ndarray, normals: np.ndarray, eye: np.ndarray) -> np.ndarray:
        """Which hits (world points and their surface normals) the camera at ``eye`` sees: bool (k,)."""
        return within_psi(points, normals, eye, self.psi)

    def render(self, points: np.ndarray, eye: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The points the camera at ``eye`` returns of the visible surface points ``points``
        (world, k × 3): some lost, outliers added, all with depth noise."""
        points = points[self._kept(points, rng)]
        count = rng.binomial(len(points), self.outliers) if len(points) else 0
        stray = rng.choice(len(points), size=count) if len(points) else np.zeros(0, int)
        sight = unit(points - eye)
        depth = np.concatenate([np.zeros(len(points)), rng.uniform(-self.outlier_span, self.outlier_span, len(stray))])
        depth += rng.normal(0.0, self.noise, len(depth))
        return np.vstack([points, points[stray]]) + np.vstack([sight, sight[stray]]) * depth[:, None]

    def _kept(self, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Which points survive losing the ``missing`` share, in discs of ``patch_radius`` about
        random points (the last disc may overshoot) or, if 0, one by one."""
        from scipy.spatial import cKDTree  # here: the camera driver's module is imported to list nodes

        if self.patch_radius == 0 or len(points) == 0:
            return rng.random(len(points)) >= self.missing
        kept, tree, target = np.ones(len(points), bool), cKDTree(points), self.missing * len(points)
        while len(points) - kept.sum() < target:
            kept[tree.query_ball_point(points[rng.choice(np.flatnonzero(kept))], self.patch_radius)] = False
        return kept


def within_psi(points: np.ndarray, normals: np.ndarray, eye: np.ndarray, psi: float) -> np.ndarray:
    """Which points (world, with their unit surface normals) are seen from ``eye`` within ``psi``
    of their normal, as a line (either face): bool (k,)."""
    sight = points - eye
    cosine = np.abs(np.einsum("ij,ij->i", sight, normals)) / np.linalg.norm(sight, axis=1)
    return cosine >= np.cos(psi)


SHINY_METAL = Material(  # the thesis's simulated metal plates (§4.6.1, Fig. 4.4; docs/reference.md)
    psi=np.radians(75.0),
    missing=0.1,  # of the visible points, lost ...
    patch_radius=0.003,  # ... in discs this size: specular holes
    outliers=0.02,
    outlier_span=0.02,
    noise=0.0004,
)
SHINY_WIRE = Material(  # a sleeved steel wire, 2.9 mm across: a few pixels wide, glinting (thesis §5.4.3)
    psi=np.radians(60.0),
    missing=0.3,
    patch_radius=0.002,
    outliers=0.02,
    outlier_span=0.01,
    noise=0.0005,
)
MATERIALS = {"shiny_metal": SHINY_METAL, "shiny_wire": SHINY_WIRE}  # what a scene object's ``material`` may name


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
        materials: dict[int, Material] | None = None,
    ) -> np.ndarray:
        """The points seen (camera frame, m), n × 3: every pixel ray cast against ``meshes``
        (world); mesh i looks as ``materials[i]`` if given, else matte (:meth:`sense`)."""
        return self.sense(raycast(meshes, self.camera, unit=False), rng, depth_sigma, outliers, materials)

    def sense(
        self,
        hits: Hits,
        rng: np.random.Generator,
        depth_sigma: float | None = None,
        outliers: float | None = None,
        materials: dict[int, Material] | None = None,
    ) -> np.ndarray:
        """The points seen (camera frame, m), n × 3, of what each pixel's ray hits: the sensor
        model alone, whichever renderer found the hits (the native ray cast, MuJoCo's depth
        image: :mod:`shokunin.engines.mujoco.camera`). ``hits``: of this camera's pixels, with
        Open3D's pinhole rays (:meth:`Camera.rays` ``unit=False``: ``t`` the depth along the
        optical axis); ``hits.mesh`` says which surface each lies on, ``materials`` how those
        that are not matte look. ``depth_sigma`` and ``outliers`` raise the noise and the
        outliers (a camera's ``noise`` fault) on every surface."""
        directions = hits.rays[:, 3:]  # float32, as cast
        lengths = np.sqrt(np.einsum("ij,ij->i", directions, directions))
        cosines = np.abs(np.einsum("ij,ij->i", hits.normals, directions)) / lengths
        kept = cosines > np.cos(np.radians(self.grazing_deg))
        special = [] if materials is None else [(hits.mesh == i, m) for i, m in sorted(materials.items())]
        for on_it, _ in special:
            kept &= ~on_it
        kept &= (rng.random(self.camera.width * self.camera.height, dtype=np.float32) > self.missing)[hits.pixels]
        directions = directions[kept] / lengths[kept, None]
        depth = hits.t[kept] * lengths[kept]  # along the ray
        depth += rng.normal(0.0, self.depth_sigma if depth_sigma is None else depth_sigma, len(depth))
        stray = rng.random(len(depth)) < (self.outliers if outliers is None else outliers)
        depth[stray] += rng.uniform(-self.outlier_span, self.outlier_span, int(stray.sum()))
        seen = [hits.rays[kept, :3] + directions * depth[:, None]]
        eye = self.camera.pose.translation
        for on_it, material in special:
            if depth_sigma is not None or outliers is not None:
                material = replace(
                    material,
                    noise=max(material.noise, depth_sigma or 0.0),
                    outliers=max(material.outliers, outliers or 0.0),
                )
            points, normals = hits.points[on_it], hits.normals[on_it]
            seen.append(material.render(points[material.seen(points, normals, eye)], eye, rng))
        return self.camera.to_camera(np.vstack(seen))


def surface_cloud(name: str, seed: int = 0, distance: float = 0.5) -> np.ndarray:
    """A simulated scanner's point cloud (world frame) of a drawing surface seen from ``distance``
    above its top, without the table: what a raw point-cloud surface looks like."""
    vertices, triangles = drawing_surface(name)
    top = vertices[:, 2].max()
    camera = Camera(*PHOXI_M, pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.0, 0.0, top + distance])))
    return camera.to_world(Scanner(camera, outliers=0.0).scan([(vertices, triangles)], np.random.default_rng(seed)))
