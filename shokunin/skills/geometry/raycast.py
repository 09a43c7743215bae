"""Ray casting a camera's pixels against triangle meshes (Open3D's ``RaycastingScene``, through
:func:`~shokunin.skills.geometry.meshes.raycasting_scene`): the first hit of each pixel's ray
within the camera's range, its point, its triangle's normal and which mesh it lies on.

:func:`raycast` casts against meshes given in the world, one scene built for the call (the
draw cell's :class:`~shokunin.skills.geometry.meshes.Scanner`, the scan cell's partial views).
:class:`PosedMeshes` keeps one scene per mesh, each in its own frame, and casts at any poses
(the rays move into each mesh's frame), for optimisers that move a plate or an arm's links at
every evaluation (the next best view and configuration).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shokunin import lazy
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.meshes import Mesh, as_mesh, raycasting_scene
from shokunin.skills.geometry.transforms import in_frame, rotated

o3d = lazy.load("open3d")
pin = lazy.load("pinocchio")


@dataclass(frozen=True, eq=False)
class Hits:
    """A ray cast's first hits, one per pixel whose ray hit a mesh within the camera's range."""

    pixels: np.ndarray  # (k,) the pixel's index, row by row (v · width + u)
    points: np.ndarray  # (k, 3) world
    normals: np.ndarray  # (k, 3) unit, the hit triangles' (outward for a closed mesh)
    mesh: np.ndarray  # (k,) index into the meshes cast against
    t: np.ndarray  # (k,) the ray parameter of the hit, in units of the ray's direction (unit rays: m)
    rays: np.ndarray  # (k, 6) the rays that hit, as cast: origin and direction (world)


def raycast(meshes: Sequence[Mesh | o3d.geometry.TriangleMesh], camera: Camera, unit: bool = True) -> Hits:
    """Every pixel's ray of ``camera`` (:meth:`Camera.rays`: unit directions, or Open3D's
    pinhole rays of unit depth) cast against ``meshes`` (world): the first hits within the
    camera's range and which mesh each lies on."""
    if not meshes:
        raise ValueError("raycast needs at least one mesh")
    scene = raycasting_scene([as_mesh(mesh) for mesh in meshes])  # geometry i is mesh i
    rays = camera.rays(unit)
    t, normals, ids = _cast(scene, rays)
    hit = np.flatnonzero(_within(camera, rays, t))
    normals = normals[hit]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    t, hit_rays = t[hit], rays[hit]
    points = hit_rays[:, :3] + t[:, None] * hit_rays[:, 3:]
    return Hits(hit, points, normals, ids[hit].astype(np.int64), t, hit_rays)


class PosedMeshes:
    """A target mesh and occluders, each fixed in its own frame, ray cast at any poses: the rays
    move into each mesh's frame instead of a scene being rebuilt; and only the rays that hit the
    target are cast against the occluders (those passing near an occluder's bounding sphere)."""

    def __init__(
        self, target: Mesh | o3d.geometry.TriangleMesh, occluders: Sequence[Mesh | o3d.geometry.TriangleMesh] = ()
    ):
        self.scenes, self.spheres = [], []
        for mesh in (target, *occluders):
            vertices, triangles = as_mesh(mesh)
            self.scenes.append(raycasting_scene([(vertices, triangles)]))
            centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
            self.spheres.append((centre, float(np.linalg.norm(vertices - centre, axis=1).max())))

    def target_hits(self, camera: Camera, poses: Sequence[pin.SE3]) -> tuple[np.ndarray, np.ndarray]:
        """The camera's first hits on the target at ``poses[0]`` within its range, not hidden by
        an occluder at ``poses[k]`` (world_T_mesh): points and normals (world)."""
        rays = camera.rays()
        t, normals = self._cast(0, rays, poses[0])
        hit = np.flatnonzero(_within(camera, rays, t))
        for index in range(1, len(self.scenes)):
            centre, radius = self.spheres[index]
            to_centre = poses[index].act(centre) - rays[hit, :3]
            along = np.einsum("ij,ij->i", to_centre, rays[hit, 3:])
            crossing = (np.einsum("ij,ij->i", to_centre, to_centre) - along**2 <= radius**2) & (along + radius > 0)
            if not crossing.any():
                continue  # no ray to the target passes near this occluder
            blocker, _ = self._cast(index, rays[hit[crossing]], poses[index])
            hidden = np.zeros(len(hit), dtype=bool)
            hidden[crossing] = blocker < t[hit[crossing]]
            hit = hit[~hidden]
        return rays[hit, :3] + t[hit, None] * rays[hit, 3:], normals[hit]

    def _cast(self, index: int, rays: np.ndarray, pose: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """Rays (world) cast at mesh ``index`` placed at ``pose``: ray parameters and the hit
        triangles' normals (world)."""
        local = np.empty((len(rays), 6), dtype=np.float32)
        local[:, :3], local[:, 3:] = in_frame(rays[:, :3], pose), rotated(rays[:, 3:], pose.rotation.T)
        t, normals, _ = _cast(self.scenes[index], local)
        return t, rotated(normals, pose.rotation)


def _cast(scene: o3d.t.geometry.RaycastingScene, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays (n × 6) cast at a scene: each ray's parameter at its first hit (inf if none), the hit
    triangle's normal and its geometry's index (float64, float64, as Open3D gives them)."""
    result = scene.cast_rays(o3d.core.Tensor(np.asarray(rays, dtype=np.float32)))
    normals = result["primitive_normals"].numpy().astype(np.float64)
    return result["t_hit"].numpy().astype(np.float64), normals, result["geometry_ids"].numpy()


def _within(camera: Camera, rays: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Which rays hit something between the camera's near and far depths (along its optical axis)."""
    depth = t * np.einsum("ij,j->i", rays[:, 3:], camera.pose.rotation[:, 2])
    return np.isfinite(t) & (camera.near <= depth) & (depth <= camera.far)


def facing_point(mesh: Mesh, direction: np.ndarray) -> np.ndarray | None:
    """The point of ``mesh`` that faces ``direction`` over its middle: the first hit of a ray
    coming from far along ``direction``, through the centre of the mesh's bounding box, against
    it (``[0, 0, 1]``: the top above the middle; ``[1, 0, 0]``: the side facing +x). None when
    the ray misses (a ring seen through its hole)."""
    vertices = np.asarray(mesh[0], dtype=float)
    heading = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, reach = (low + high) / 2, float(np.linalg.norm(high - low)) + 1.0
    start = centre + reach * heading
    t, _, _ = _cast(raycasting_scene([mesh]), np.array([[*start, *-heading]]))
    return start - t[0] * heading if np.isfinite(t[0]) else None
