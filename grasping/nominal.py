"""Nominal grasp poses computed from an object's known shape and pose (numpy only, no simulator).

Grasp-frame convention (shared with ``world.motion`` and any later perception pipeline): the pose is that of
the panda's ``panda_grasptarget`` link (link 11, 0.105 m in front of the hand frame), position = the point
midway between the fingertips, orientation = a pybullet ``(x, y, z, w)`` quaternion whose axes are
  z: the approach direction, pointing out of the palm towards the object;
  y: the closing axis, along which the two fingers slide towards each other;
  x: y cross z (the hand's thin side).
A parallel-jaw grasp is symmetric under a half turn about z, so motion may use either of the two.
Top-down grasps use x = the horizontal direction from the robot base to the object (the panda's natural
wrist); sideways grasps use x = straight down, the wrist posture in which a panda mounted at table height
reaches low objects without its forearm touching the table (measured; x = up needs joint 6 past its limit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bus.messages import Pose
from scenarios.schema import GripperSpec, ObjectSpec

HAND_FRONT = 0.039
FINGERTIP_BEYOND = 0.0075
HAND_HALF_THICKNESS = 0.0316
TOPDOWN_TABLE_CLEARANCE = 0.016
SIDEWAYS_TABLE_CLEARANCE = 0.05
AZIMUTH_STEP_DEG = 15.0
SIDEWAYS_TILT_DEG = 0.0  # pitching the approach down pushed the wrist into joint 5's limit on lift and carry
TOPDOWN_TOP_MARGIN = 0.012
PREGRASP_DISTANCE = 0.12


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a pybullet (x, y, z, w) quaternion."""
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def matrix_to_quat(m: np.ndarray) -> tuple[float, float, float, float]:
    """A pybullet (x, y, z, w) quaternion of a rotation matrix, w >= 0."""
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
    return tuple(float(v) for v in arr)  # type: ignore[return-value]


def frame_quat(x_axis: np.ndarray, y_axis: np.ndarray, z_axis: np.ndarray) -> tuple[float, float, float, float]:
    return matrix_to_quat(np.column_stack([x_axis, y_axis, z_axis]))


def flipped(orientation: Sequence[float]) -> tuple[float, float, float, float]:
    """The same parallel-jaw grasp turned half a turn about its approach axis."""
    m = quat_to_matrix(orientation)
    return frame_quat(-m[:, 0], -m[:, 1], m[:, 2])


def width_along(spec: ObjectSpec, orientation: Sequence[float], axis: Sequence[float]) -> float:
    """The object's extent along a world direction (the support width a closing axis has to span)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    if spec.shape == "sphere":
        return float(spec.size[0])
    r = quat_to_matrix(orientation)
    local = r.T @ a
    sx, sy, sz = spec.size
    if spec.shape == "box":
        return float(abs(local[0]) * sx + abs(local[1]) * sy + abs(local[2]) * sz)
    radial = math.hypot(local[0], local[1])
    return float(radial * sx + abs(local[2]) * sz)


def _horizontal(v: np.ndarray) -> np.ndarray:
    return _horizontal_rows(np.asarray(v, dtype=float)[None], np.array([1.0, 0.0, 0.0]))[0]


def nominal_grasp(
    position: Sequence[float],
    orientation: Sequence[float],
    spec: ObjectSpec,
    gripper: GripperSpec,
    base: Sequence[float],
    table_top: float = 0.625,
) -> Pose:
    """The grasp pose for an object at ``position``/``orientation`` by a robot whose base is (x, y, yaw_deg).

    ``top-down`` (and ``any``) approaches straight down, closing across the object's narrowest horizontal
    extent; ``sideways`` approaches horizontally along the line from the robot base to the object with the
    closing axis horizontal, at the object's centre height but high enough for the palm to clear the table.
    """
    c = np.asarray(position, dtype=float)
    radial = _horizontal(c - np.array([base[0], base[1], c[2]]))
    left = np.array([-radial[1], radial[0], 0.0])
    bottom = c[2] - spec.size[2] / 2.0
    if spec.shape == "sphere":
        bottom = c[2] - spec.size[0] / 2.0
    top = bottom + spec.size[2]

    if gripper.orientation == "sideways":
        tilt = math.radians(min(gripper.max_tilt_deg, SIDEWAYS_TILT_DEG))
        z = math.cos(tilt) * radial - math.sin(tilt) * np.array([0.0, 0.0, 1.0])
        y = left
        x = np.cross(y, z)
        height = max(c[2], bottom + SIDEWAYS_TABLE_CLEARANCE, table_top + SIDEWAYS_TABLE_CLEARANCE)
        return Pose(position=(float(c[0]), float(c[1]), float(height)), orientation=frame_quat(x, y, z))

    z = np.array([0.0, 0.0, -1.0])
    y = -left
    if spec.shape == "box":
        r = quat_to_matrix(orientation)
        ax = _horizontal(r[:, 0])
        ay = _horizontal(r[:, 1])
        wx = width_along(spec, orientation, ax)
        wy = width_along(spec, orientation, ay)
        y = ax if wx <= wy else ay
    if float(np.dot(y, left)) > 0:
        y = -y
    x = np.cross(y, z)
    floor = max(bottom, table_top) + TOPDOWN_TABLE_CLEARANCE
    height = max(c[2], top - HAND_FRONT + TOPDOWN_TOP_MARGIN, floor)
    height = min(height, top - 0.01) if top - 0.01 > floor else floor
    return Pose(position=(float(c[0]), float(c[1]), float(height)), orientation=frame_quat(x, y, z))


def pregrasp(grasp: Pose, distance: float = PREGRASP_DISTANCE) -> Pose:
    """The pose ``distance`` back from ``grasp`` along its approach axis."""
    z = quat_to_matrix(grasp.orientation)[:, 2]
    pos = np.asarray(grasp.position) - distance * z
    return Pose(position=(float(pos[0]), float(pos[1]), float(pos[2])), orientation=grasp.orientation)


def box_orientation(spec: ObjectSpec, orientation: Sequence[float] | None) -> Sequence[float] | None:
    """The orientation ``snap_to_gripper`` squares a top-down grasp to: a box's own, none for a round object."""
    return orientation if spec.shape == "box" else None


def snap_to_gripper(
    grasp: Pose,
    gripper: GripperSpec,
    base: Sequence[float],
    table_top: float = 0.625,
    square_to: Sequence[float] | None = None,
) -> Pose:
    """A perceived grasp turned into the exact posture the gripper constraint names, keeping where it grasps.

    The orientation filter admits grasps within ``max_tilt_deg`` of the ideal, but a table-height arm that
    executes a tilted or off-axis grasp often cannot carry afterwards (measured). So execution keeps the
    grasp centre and, top-down, the perceived closing axis (to ``AZIMUTH_STEP_DEG``) with the approach
    straight down; sideways it approaches along the line from the base, level, which is the one posture in
    which a sideways panda carries (the filters already checked that the object fits the jaws that way).
    Top-down, given a box's orientation (``square_to``), the closing axis turns to the nearer of the box's two
    horizontal axes: a box is held square, not across its diagonal; a round object is held across the
    perceived axis, the one its grasp was scored for.
    """
    if gripper.orientation not in ("sideways", "top-down"):
        return grasp
    pos, rot = snap_poses(np.asarray([grasp.position], dtype=float), quat_to_matrix(grasp.orientation)[None],
                          gripper, base, table_top, square_to)
    x, y, z = rot[0].T
    return Pose(position=tuple(float(v) for v in pos[0]), orientation=frame_quat(x, y, z))  # type: ignore[arg-type]


def _horizontal_rows(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Each row of ``v`` (Kx3) flattened onto the floor and made unit length; ``fallback`` where it is vertical."""
    h = np.column_stack([v[:, 0], v[:, 1], np.zeros(len(v))])
    n = np.linalg.norm(h, axis=1, keepdims=True)
    return np.where(n > 1e-9, h / np.maximum(n, 1e-12), fallback)


def _to_step(h: np.ndarray) -> np.ndarray:
    """Horizontal unit vectors turned to the nearest multiple of ``AZIMUTH_STEP_DEG``."""
    step = math.radians(AZIMUTH_STEP_DEG)
    az = np.round(np.arctan2(h[:, 1], h[:, 0]) / step) * step
    return np.column_stack([np.cos(az), np.sin(az), np.zeros(len(h))])


def snap_poses(
    positions: np.ndarray, rotations: np.ndarray, gripper: GripperSpec, base: Sequence[float],
    table_top: float = 0.625, square_to: Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``snap_to_gripper`` for K grasps at once (positions Kx3, rotations Kx3x3, world frame). A kept closing
    axis is turned to the nearest ``AZIMUTH_STEP_DEG``, so that nearby candidates share an executed pose and
    the planner's kept answers (``Delivery.planned``, per executed pose) serve them all, frame after frame."""
    c = np.asarray(positions, dtype=float).reshape(-1, 3).copy()
    r = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    if gripper.orientation not in ("sideways", "top-down"):
        return c, r.copy()
    down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), c.shape)
    radial = _horizontal_rows(c - np.array([base[0], base[1], 0.0]), np.array([1.0, 0.0, 0.0]))
    if gripper.orientation == "sideways":
        z = radial
        x = down
        y = np.cross(z, x)
        c[:, 2] = np.maximum(c[:, 2], table_top + SIDEWAYS_TABLE_CLEARANCE)
        return c, np.stack([x, y, z], axis=-1)
    left = np.column_stack([-radial[:, 1], radial[:, 0], np.zeros(len(c))])
    y = _to_step(_horizontal_rows(r[:, :, 1], left))
    if square_to is not None:
        o = quat_to_matrix(square_to)
        ax, ay = _horizontal(o[:, 0]), _horizontal(o[:, 1])
        y = np.where((np.abs(y @ ax) >= np.abs(y @ ay))[:, None], ax, ay)
    y = np.where((np.einsum("kj,kj->k", y, left) > 0)[:, None], -y, y)
    x = np.cross(y, down)
    c[:, 2] = np.maximum(c[:, 2], table_top + TOPDOWN_TABLE_CLEARANCE)
    return c, np.stack([x, y, down], axis=-1)
