"""Small geometry the skills share: unit vectors, the rotation between two directions, rigid
transforms of point arrays, poses from 4 × 4 matrices, and a mesh's triangle corners, normals
and areas.

Poses are ``pin.SE3`` (``world_T_frame``: a point p in the frame is ``R p + t`` in the world);
points are n × 3 arrays in metres. The point transforms use ``np.einsum`` rather than
``points @ R.T``, which is slower for n × 3 arrays on busy cores (BLAS); they take the rotation
in C order (einsum's sums depend on the layout, and ``pin.SE3.rotation`` comes in Fortran order),
so the same points and rotation give the same numbers whichever way the rotation is stored.
"""

from __future__ import annotations

import numpy as np

from shokunin import lazy

pin = lazy.load("pinocchio")


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` over its length: a vector, or each row of an n × 3 array."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return v / np.sqrt(v @ v)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (np.cross costs ~20× more on one pair; simulations and
    mappings call this per step or per point)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation (3 × 3) turning direction ``a`` onto direction ``b`` the short way (neither
    need be unit); for opposite directions a half turn about an axis across ``a``."""
    return pin.Quaternion.FromTwoVectors(np.asarray(a, dtype=float), np.asarray(b, dtype=float)).matrix()


def rotated(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``points`` (n × 3) turned by ``rotation``: ``points @ rotation.T``."""
    return np.einsum("ij,nj->ni", np.ascontiguousarray(rotation), points)


def transformed(points: np.ndarray, pose: pin.SE3) -> np.ndarray:
    """``points`` (n × 3) given in the frame of ``pose`` (``world_T_frame``), in the world."""
    return rotated(points, pose.rotation) + pose.translation


def in_frame(points: np.ndarray, pose: pin.SE3) -> np.ndarray:
    """``points`` (n × 3, world) in the frame of ``pose``: the inverse of :func:`transformed`."""
    return np.einsum("ji,nj->ni", np.ascontiguousarray(pose.rotation), points - pose.translation)


def pose_from_matrix(matrix: np.ndarray) -> pin.SE3:
    """The ``pin.SE3`` of a 4 × 4 homogeneous matrix (Open3D's registrations give those); the
    inverse of ``pose.homogeneous``."""
    matrix = np.asarray(matrix, dtype=float)
    return pin.SE3(matrix[:3, :3].copy(), matrix[:3, 3].copy())


def rigid(pose: pin.SE3, name: str = "pose") -> pin.SE3:
    """``pose`` if it is a ``pin.SE3`` with a proper rotation; ValueError naming ``name`` otherwise."""
    if not isinstance(pose, pin.SE3):
        raise ValueError(f"the {name} is a pin.SE3 (world_T_frame, a rigid transform), got {type(pose).__name__}")
    rotation = pose.rotation
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise ValueError(f"the {name} is a rigid transform (rotation and translation), got {pose.homogeneous.tolist()}")
    return pose


def triangle_corners(mesh: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three corners (each m × 3) of every triangle of a mesh ``(vertices, triangles)``."""
    vertices, triangles = mesh
    return vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]


def triangle_normals_and_areas(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unit normals (m × 3, by the right hand a → b → c; zero for a degenerate triangle) and the
    areas (m,) of triangles given by their corners, e.g. ``triangle_normals_and_areas(*triangle_corners(mesh))``."""
    cross = np.cross(b - a, c - a)
    twice = np.linalg.norm(cross, axis=-1)
    return cross / np.maximum(twice, 1e-300)[..., None], 0.5 * twice
