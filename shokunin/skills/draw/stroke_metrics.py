"""How much a mapping deforms a drawing (thesis eqs. 3.3–3.5), with real geodesic distances.

- e_l (eq. 3.3): (geodesic |sᵢsᵢ₊₁| − |cᵢcᵢ₊₁|) / |cᵢcᵢ₊₁| over adjacent points of a stroke;
- e_g (eq. 3.4): geodesic |sₘsₙ| − |cₘcₙ| over the closest points of two strokes that touch or
  cross in 2D (for a lattice, its crossings, where |cₘcₙ| = 0);
- e_α (eq. 3.5): the change of the angle between the two strokes' tangents there.

Geodesics run on a triangle mesh (the known mesh, or one reconstructed from a point cloud): the
mapped points are inserted into it as vertices (each face holding some is re-triangulated) and
``potpourri3d``'s edge-flip solver straightens the path between each pair into a geodesic.
Averages are of absolute values; e_g in metres, e_α in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy

from shokunin import lazy
from shokunin.skills.draw.mapping import Mapping
from shokunin.skills.geometry.meshes import Mesh, raycasting_scene

o3d = lazy.load("open3d")
pp3d = lazy.load("potpourri3d")

INTERIOR = 1e-7  # barycentric margin that keeps inserted points off the faces' edges


class GeodesicMesh:
    """A mesh with query points inserted as vertices, for geodesic distances between them."""

    def __init__(self, mesh: Mesh, points: np.ndarray):
        vertices, triangles = np.asarray(mesh[0], dtype=float), np.asarray(mesh[1], dtype=np.int64)
        unique, self.index_of = np.unique(np.round(points, 9), axis=0, return_inverse=True)
        found = raycasting_scene([(vertices, triangles)]).compute_closest_points(
            o3d.core.Tensor(unique.astype(np.float32))
        )
        faces = found["primitive_ids"].numpy().astype(np.int64)
        uvs = found["primitive_uvs"].numpy().astype(float).clip(INTERIOR, 1.0)
        over = uvs.sum(axis=1) > 1.0 - INTERIOR
        uvs[over] *= (1.0 - INTERIOR) / uvs[over].sum(axis=1, keepdims=True)
        new_vertices, kept, added = [vertices], np.ones(len(triangles), dtype=bool), []
        vertex_of = np.empty(len(unique), dtype=np.int64)
        count = len(vertices)
        for face in np.unique(faces):
            members = np.flatnonzero(faces == face)
            corners = triangles[face]
            local = np.vstack([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], uvs[members]])  # (u, v): weights of corners 1 and 2
            positions = (
                vertices[corners[0]]
                + local[3:, :1] * (vertices[corners[1]] - vertices[corners[0]])
                + local[3:, 1:] * (vertices[corners[2]] - vertices[corners[0]])
            )
            ids = np.concatenate([corners, count + np.arange(len(members))])
            vertex_of[members] = ids[3:]
            count += len(members)
            new_vertices.append(positions)
            pieces = scipy.spatial.Delaunay(local).simplices
            u, v = local[pieces[:, 1]] - local[pieces[:, 0]], local[pieces[:, 2]] - local[pieces[:, 0]]
            flipped = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] < 0  # keep the face's orientation
            pieces[flipped] = pieces[flipped][:, [0, 2, 1]]
            added.append(ids[pieces])
            kept[face] = False
        self.vertices = np.vstack(new_vertices)
        self.triangles = np.vstack([triangles[kept], *added]) if added else triangles
        self.vertex_of = vertex_of
        self.solver = pp3d.EdgeFlipGeodesicSolver(self.vertices, self.triangles)

    def distance(self, i: int, j: int) -> float:
        """The geodesic distance between query points ``i`` and ``j``."""
        a, b = self.vertex_of[self.index_of[i]], self.vertex_of[self.index_of[j]]
        if a == b:
            return 0.0
        path = self.solver.find_geodesic_path(int(a), int(b))
        return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@dataclass
class MappingErrors:
    e_l: np.ndarray  # per adjacent pair
    e_g: np.ndarray  # m, per touching pair of strokes
    e_alpha: np.ndarray  # deg

    def averages(self) -> dict[str, float]:
        return {
            name: float(np.mean(np.abs(values))) if len(values) else 0.0
            for name, values in (("e_l", self.e_l), ("e_g", self.e_g), ("e_alpha", self.e_alpha))
        }


def crossings(mapping: Mapping, touch: float = 1e-6) -> list[tuple[int, int, int, int]]:
    """(stroke a, point m, stroke b, point n) of the closest 2D points of every pair of strokes
    that touch or cross (closer than ``touch``)."""
    found = []
    for a, first in enumerate(mapping.strokes):
        tree = scipy.spatial.cKDTree(first.source)
        for b in range(a + 1, len(mapping.strokes)):
            distances, nearest = tree.query(mapping.strokes[b].source)
            n = int(np.argmin(distances))
            if distances[n] < touch:
                found.append((a, int(nearest[n]), b, n))
    return found


def mapping_errors(mapping: Mapping, mesh: Mesh) -> MappingErrors:
    """e_l, e_g and e_α of a mapping, with geodesics on ``mesh``."""
    offsets = np.cumsum([0] + [len(s.points) for s in mapping.strokes])
    geodesic = GeodesicMesh(mesh, np.vstack([s.points for s in mapping.strokes]))
    e_l = []
    for k, stroke in enumerate(mapping.strokes):
        planar = np.linalg.norm(np.diff(stroke.source, axis=0), axis=1)
        for i, length in enumerate(planar):
            if length > 0:
                e_l.append((geodesic.distance(offsets[k] + i, offsets[k] + i + 1) - length) / length)
    e_g, e_alpha = [], []
    tangents = [(np.gradient(s.points, axis=0), np.gradient(s.source, axis=0)) for s in mapping.strokes]  # 3D, 2D
    for a, m, b, n in crossings(mapping):
        first, second = mapping.strokes[a], mapping.strokes[b]
        e_g.append(
            geodesic.distance(offsets[a] + m, offsets[b] + n)
            - float(np.linalg.norm(first.source[m] - second.source[n]))
        )
        e_alpha.append(abs(_angle(tangents[a][0][m], tangents[b][0][n]) - _angle(tangents[a][1][m], tangents[b][1][n])))
    return MappingErrors(np.array(e_l), np.array(e_g), np.array(e_alpha))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0))))
