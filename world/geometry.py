"""Rigid-body geometry that the world, grasping and perception share: quaternions, frames, the objects' extents
and the grasp-frame convention. Pure numpy (no simulator, no bus), arrays in and arrays out, so that each of
them imports it and none imports another for its maths.

Quaternions are pybullet's ``(x, y, z, w)``; rotation matrices are 3x3 with the frame's axes as columns; a
transform is 4x4 (parent <- frame).

Grasp-frame convention (each arm model's frame in ``world.arms``; on the panda its ``panda_grasptarget`` link,
0.105 m in front of the hand frame): position = the point midway between the fingertips, and its axes are
  z: the approach direction, pointing out of the palm towards the object (``approach_axis``);
  y: the closing axis, along which the two fingers slide towards each other (``closing_axis``);
  x: y cross z (the hand's thin side).
A parallel-jaw grasp is symmetric under a half turn about z, so motion may use either of the two (``flipped``).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Quat",
    "Solid",
    "Vec3",
    "approach_axis",
    "closing_axis",
    "flipped",
    "frame_from_world",
    "frame_quat",
    "from_frame",
    "half_height",
    "matrix_to_quat",
    "pose_matrix",
    "quat_to_matrix",
    "tilt_deg",
    "to_frame",
    "transform",
    "width_along",
    "yaw_quaternion",
    "yawed",
]

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
Array = NDArray[np.float64]


class Solid(Protocol):
    """What the extent rules read of an object (``scenarios.schema.ObjectSpec`` fits): its shape, bounding extents
    x, y, z in metres (the diameter for round shapes) about its body frame, and a mesh's vertices in that frame
    (None for a primitive)."""

    @property
    def shape(self) -> str: ...

    @property
    def size(self) -> tuple[float, float, float]: ...

    @property
    def vertices(self) -> NDArray[np.float64] | None: ...


# quaternions and rotation matrices ---------------------------------------------------------------------------
def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix of an ``(x, y, z, w)`` quaternion (not necessarily of unit length)."""
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=np.float64).reshape(4))
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def matrix_to_quat(rotation: ArrayLike) -> Quat:
    """The unit ``(x, y, z, w)`` quaternion, w >= 0, of a rotation matrix."""
    m = np.asarray(rotation, dtype=np.float64)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    arr = np.array(q)
    arr /= np.linalg.norm(arr)
    if arr[3] < 0:
        arr = -arr
    return (float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]))


def frame_quat(x_axis: ArrayLike, y_axis: ArrayLike, z_axis: ArrayLike) -> Quat:
    """The quaternion of the frame whose axes (world frame) are the three given unit vectors."""
    return matrix_to_quat(np.column_stack([x_axis, y_axis, z_axis]))


def yaw_quaternion(yaw_deg: float) -> Quat:
    """A turn of ``yaw_deg`` degrees about the vertical."""
    h = math.radians(yaw_deg) / 2.0
    return (0.0, 0.0, math.sin(h), math.cos(h))


def yawed(q: ArrayLike, angle: float) -> Quat:
    """Orientation ``q`` turned ``angle`` radians about the world's vertical."""
    m = quat_to_matrix(q)
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ m
    return frame_quat(r[:, 0], r[:, 1], r[:, 2])


def stand_up(orientation: ArrayLike) -> Array:
    """The smallest rotation (3x3, in the world frame) that turns a body at ``orientation`` so that its z axis
    points up: how a hand turns an object lying on its side as it carries it; upside down, a half turn about the
    world's x axis."""
    z = quat_to_matrix(orientation)[:, 2]
    axis = np.cross(z, [0.0, 0.0, 1.0])
    s, c = float(np.linalg.norm(axis)), float(z[2])
    if s < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * cross + (1.0 - c) * (cross @ cross)  # Rodrigues, angle atan2(s, c)


def tilt_deg(orientation: ArrayLike) -> float:
    """Angle between a body's z axis and the world's vertical, from its quaternion."""
    q = [float(c) for c in np.asarray(orientation, dtype=np.float64).reshape(4)]
    x, y = q[0], q[1]
    n = sum(c * c for c in q) or 1.0
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / n))))


# the grasp-frame convention ------------------------------------------------------------------------------------
def approach_axis(orientation: ArrayLike) -> Array:
    """A grasp frame's approach direction (its z axis, out of the palm towards the object)."""
    return quat_to_matrix(orientation)[:, 2]


def closing_axis(orientation: ArrayLike) -> Array:
    """A grasp frame's closing axis (its y axis, along which the fingers slide towards each other)."""
    return quat_to_matrix(orientation)[:, 1]


def flipped(orientation: ArrayLike) -> Quat:
    """The same parallel-jaw grasp turned half a turn about its approach axis."""
    m = quat_to_matrix(orientation)
    return frame_quat(-m[:, 0], -m[:, 1], m[:, 2])


# frames and points ---------------------------------------------------------------------------------------------
def pose_matrix(position: ArrayLike, orientation: ArrayLike) -> Array:
    """4x4 transform parent <- frame of a frame at ``position`` with ``orientation`` in its parent."""
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(orientation)
    t[:3, 3] = np.asarray(position, dtype=np.float64)
    return t


def frame_from_world(position: ArrayLike, orientation: ArrayLike) -> Array:
    """4x4 transform frame <- world for a frame whose world pose is (``position``, ``orientation``)."""
    r = quat_to_matrix(orientation)
    t = np.eye(4)
    t[:3, :3] = r.T
    t[:3, 3] = -r.T @ np.asarray(position, dtype=np.float64)
    return t


def transform(points: ArrayLike, matrix: ArrayLike) -> Array:
    """A 4x4 rigid transform applied to (N, 3) points."""
    m = np.asarray(matrix, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def to_frame(points: ArrayLike, position: ArrayLike, orientation: ArrayLike) -> Array:
    """World-frame (N, 3) points expressed in the frame at world pose (``position``, ``orientation``)."""
    return transform(points, frame_from_world(position, orientation))


def from_frame(points: ArrayLike, position: ArrayLike, orientation: ArrayLike) -> Array:
    """Inverse of ``to_frame``: points given in that frame, back in the world frame."""
    return transform(points, pose_matrix(position, orientation))


# the objects' extents ------------------------------------------------------------------------------------------
def half_height(solid: Solid) -> float:
    """How far an object's centre stands above what it rests on (a sphere's diameter is its ``size[0]``; a mesh's
    centre is its bounding box's, ``world.meshes``)."""
    return (solid.size[0] if solid.shape == "sphere" else solid.size[2]) / 2


def width_along(solid: Solid, orientation: ArrayLike, axis: ArrayLike) -> float:
    """The object's extent along a world direction (the support width a closing axis has to span)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    if solid.shape == "sphere":
        return float(solid.size[0])
    r = quat_to_matrix(orientation)
    local = r.T @ a
    vertices = solid.vertices
    if vertices is not None:
        along = vertices @ local
        return float(along.max() - along.min())
    sx, sy, sz = solid.size
    if solid.shape == "box":
        return float(abs(local[0]) * sx + abs(local[1]) * sy + abs(local[2]) * sz)
    radial = math.hypot(local[0], local[1])
    return float(radial * sx + abs(local[2]) * sz)
