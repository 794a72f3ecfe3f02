"""Nominal grasp poses computed from an object's known shape and pose, and grasps snapped to the posture the
gripper constraint names (numpy only, no simulator).

Poses follow the grasp-frame convention of ``world.geometry`` (z = approach, y = closing axis, x = y cross z).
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
from world.geometry import approach_axis, frame_quat, half_height, quat_to_matrix, width_along

HAND_FRONT = 0.039
FINGERTIP_BEYOND = 0.0075
HAND_HALF_THICKNESS = 0.0316
TOPDOWN_TABLE_CLEARANCE = 0.016
SIDEWAYS_TABLE_CLEARANCE = 0.05
AZIMUTH_STEP_DEG = 15.0
SIDEWAYS_TILT_DEG = 0.0  # pitching the approach down pushed the wrist into joint 5's limit on lift and carry
TOPDOWN_TOP_MARGIN = 0.012
PREGRASP_DISTANCE = 0.12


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
    bottom = c[2] - half_height(spec)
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
    pos = np.asarray(grasp.position) - distance * approach_axis(grasp.orientation)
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
    px, py, pz = (float(v) for v in pos[0])
    return Pose(position=(px, py, pz), orientation=frame_quat(x, y, z))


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
