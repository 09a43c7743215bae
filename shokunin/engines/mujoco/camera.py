"""The camera's hits rendered by MuJoCo, for the scanner's sensor model
(:meth:`~shokunin.skills.geometry.scanner.Scanner.sense`): the same record the native ray cast
gives (:class:`~shokunin.skills.geometry.raycast.Hits`), so both renderers go through one
material model.

From :meth:`~shokunin.engines.mujoco.physics.MujocoCell.view`: each pixel's depth along Open3D's
pinhole ray (unit depth) and its geom, which names the surface (``Hits.mesh`` is the geom id;
:func:`geom_materials` keys the materials the same way). The renderer gives no normals, so the
hit surface's normal is the cross product of the hit point's tangents along the image's u and v,
from the depth's steps to neighbouring pixels on the same geom, the smaller step of the two
sides (none across an edge, nor across a box's crease); a pixel with no such neighbour along u
or v gives no hit (a lone pixel: no pattern decoded). An occluder (the ``occlusion`` fault's
disc) is ray cast alone (Open3D, as the native camera does), the nearer hit kept per pixel.
"""

from __future__ import annotations

import mujoco
import numpy as np

from shokunin.engines.mujoco.physics import View
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.meshes import Mesh
from shokunin.skills.geometry.raycast import Hits, raycast
from shokunin.skills.geometry.scanner import Material

OCCLUDER = -2  # Hits.mesh of the occluder's pixels: no geom, matte


def view_hits(view: View, occluder: Mesh | None = None) -> Hits:
    """What each of the camera's pixels hits in ``view`` within its range, ``occluder`` (world)
    in front of it if given: as the native ray cast's record (its ``t`` the depth)."""
    camera, depth = view.camera, view.depth.ravel()
    geoms = view.geoms.reshape(view.depth.shape)
    du, dv = (_slope(view.depth, geoms, axis).ravel() for axis in (1, 0))
    hit = (camera.near <= depth) & (depth <= camera.far) & np.isfinite(du) & np.isfinite(dv)
    pixels, t = np.flatnonzero(hit), depth[hit]
    normals = _normals(camera, pixels, t, du[hit], dv[hit])
    rays = view.rays[hit]
    hits = Hits(pixels, rays[:, :3] + rays[:, 3:] * t[:, None], normals, view.geoms[hit], t, rays)
    if occluder is None:
        return hits
    return _nearer(hits, raycast([occluder], camera, unit=False), camera.width * camera.height)


def _slope(depth: np.ndarray, geoms: np.ndarray, axis: int) -> np.ndarray:
    """Each pixel's depth step (m a pixel) along ``axis`` (1: u, 0: v) to its neighbour on the
    same geom, the smaller of the two if both are (NaN: neither)."""
    ahead, behind = [slice(None)] * 2, [slice(None)] * 2
    ahead[axis], behind[axis] = slice(1, None), slice(None, -1)
    same = (geoms[tuple(ahead)] == geoms[tuple(behind)]) & (geoms[tuple(behind)] >= 0)
    step = np.where(same, np.diff(depth, axis=axis), np.nan)
    before, after = [(0, 0)] * 2, [(0, 0)] * 2
    before[axis], after[axis] = (1, 0), (0, 1)
    backward = np.pad(step, before, constant_values=np.nan)
    forward = np.pad(step, after, constant_values=np.nan)
    return np.where(np.isnan(forward) | (np.abs(backward) < np.abs(forward)), backward, forward)


def _normals(camera: Camera, pixels: np.ndarray, z: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Unit normals (world, toward the camera) of the surface at ``pixels`` of depth ``z`` and
    depth slopes ``du``, ``dv`` (m a pixel): the cross product of the point's tangents along u
    and v, the point being z · ((u − cx) / fx, (v − cy) / fy, 1)."""
    v, u = np.divmod(pixels, camera.width)
    x, y = (u + 0.5 - camera.cx) / camera.fx, (v + 0.5 - camera.cy) / camera.fy
    local = np.column_stack([camera.fx * du, camera.fy * dv, -(camera.fx * x * du + camera.fy * y * dv + z)])
    local /= np.sqrt(np.einsum("ij,ij->i", local, local))[:, None]
    return local @ camera.pose.rotation.T


def _nearer(hits: Hits, front: Hits, size: int) -> Hits:
    """Per pixel of the ``size`` of one camera, the nearer of two renders: ``front`` (the
    occluder, OCCLUDER) where it is nearer or ``hits`` has none."""
    t = np.full(size, np.inf)
    t[hits.pixels] = hits.t
    ahead = front.t < t[front.pixels]
    kept = ~np.isin(hits.pixels, front.pixels[ahead])
    pixels = np.concatenate([hits.pixels[kept], front.pixels[ahead]])
    order = np.argsort(pixels, kind="stable")

    def merged(mine: np.ndarray, theirs: np.ndarray) -> np.ndarray:
        return np.concatenate([mine[kept], theirs[ahead]])[order]

    mesh = np.full(len(front.pixels), OCCLUDER)
    return Hits(
        pixels[order],
        merged(hits.points, front.points),
        merged(hits.normals, front.normals),
        merged(hits.mesh, mesh),
        merged(hits.t, front.t),
        merged(hits.rays, front.rays),
    )


def geom_materials(model: mujoco.MjModel, materials: dict[str, Material]) -> dict[int, Material]:
    """The materials of named geoms (a scan cell's workpiece: its name) by geom id, as
    ``Hits.mesh`` names the surfaces of a render."""
    ids = {name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in materials}
    missing = [name for name, geom in ids.items() if geom < 0]
    if missing:
        raise ValueError(f"no geom named {missing} in the MuJoCo cell")
    return {ids[name]: material for name, material in materials.items()}
