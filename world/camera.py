"""Head-camera rendering: where each robot's camera sits and one TinyRenderer frame of metric depth and body ids.

Pure pybullet and no bus traffic, so the world server, the tests and the benchmarks render identically.
TinyRenderer in DIRECT mode is used because the EGL plugin returns empty segmentation masks here.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from bus.messages import CameraHeader, Pose
from scenarios.schema import CameraSpec
from world.geometry import matrix_to_quat, quat_to_matrix
from world.scene import Scene

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class CameraPlacement:
    """A camera's world pose (optical frame: x right, y down, z along the optical axis) and its pybullet matrices."""

    position: Vec3
    orientation: Quat
    view_matrix: tuple[float, ...]
    proj_matrix: tuple[float, ...]


def head_camera(
    base_position: Sequence[float], base_orientation: Sequence[float], spec: CameraSpec
) -> CameraPlacement:
    """The head camera of a robot whose base is at the given world pose: at ``spec.mount`` in the base frame,
    looking at ``spec.look_at`` (base frame), its image rows level with the floor."""
    r_base = quat_to_matrix(base_orientation)
    base = np.asarray(base_position, dtype=np.float64)
    eye = base + r_base @ np.asarray(spec.mount, dtype=np.float64)
    forward = base + r_base @ np.asarray(spec.look_at, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    optical = np.column_stack([right, -up, forward])
    view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist())
    proj = p.computeProjectionMatrixFOV(spec.fov_deg, spec.width / spec.height, spec.near, spec.far)
    return CameraPlacement(
        position=(float(eye[0]), float(eye[1]), float(eye[2])), orientation=matrix_to_quat(optical),
        view_matrix=tuple(float(v) for v in view), proj_matrix=tuple(float(v) for v in proj),
    )


def metric_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] to metres along the optical axis (float32; the far plane stays ``far``)."""
    b = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * b)).astype(np.float32)


def render(client: int, placement: CameraPlacement, spec: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """Metric depth (float32 HxW) and segmentation (int32 HxW: body id, -1 for none) from TinyRenderer."""
    _, _, _, depth, seg = p.getCameraImage(
        spec.width, spec.height, list(placement.view_matrix), list(placement.proj_matrix),
        renderer=p.ER_TINY_RENDERER, physicsClientId=client,
    )
    depth = np.asarray(depth, dtype=np.float32).reshape(spec.height, spec.width)
    seg = np.asarray(seg, dtype=np.int32).reshape(spec.height, spec.width)
    seg[seg < 0] = -1
    return metric_depth(depth, spec.near, spec.far), seg


def object_labels(scene: Scene) -> dict[str, str]:
    """Segmentation body id (as a string) -> object name, for every object of the scene."""
    return {str(body): name for name, body in scene.objects.items()}


def render_head_camera(
    scene: Scene, robot: str, seq: int, sim_time: float, spec: CameraSpec | None = None
) -> tuple[CameraHeader, np.ndarray, np.ndarray]:
    """One frame of ``robot``'s head camera: its header, metric depth and body-id segmentation."""
    r = scene.robots[robot]
    spec = spec or r.spec.camera
    placement = head_camera(r.base_position, r.base_orientation, spec)
    wall = time.time()
    depth, seg = render(scene.client, placement, spec)
    header = CameraHeader(
        robot=robot, seq=seq, sim_time=sim_time, wall_time=wall, width=spec.width, height=spec.height,
        view_matrix=list(placement.view_matrix), proj_matrix=list(placement.proj_matrix), near=spec.near,
        far=spec.far, camera=Pose(position=placement.position, orientation=placement.orientation),
        base=Pose(position=r.base_position, orientation=r.base_orientation), labels=object_labels(scene),
    )
    return header, depth, seg
