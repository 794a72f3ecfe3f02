"""Depth images to point clouds and between frames: pure numpy, vectorised, arrays in and arrays out.

Depth is metric (metres along the optical axis) as carried by camera frames on the bus; matrices are
pybullet's 16-float column-major view and projection matrices. Quaternions are x, y, z, w.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

FAR_MARGIN = 1e-3


def matrix_from_quaternion(q: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of a (not necessarily unit) x, y, z, w quaternion."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """x, y, z, w unit quaternion (w >= 0) of a 3x3 rotation matrix."""
    m = np.asarray(r, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    qa = np.asarray(q) / np.linalg.norm(q)
    if qa[3] < 0:
        qa = -qa
    return (float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))


def pose_matrix(position: Sequence[float], orientation: Sequence[float]) -> np.ndarray:
    """4x4 transform parent<-frame of a frame at ``position`` with ``orientation`` in its parent."""
    t = np.eye(4)
    t[:3, :3] = matrix_from_quaternion(orientation)
    t[:3, 3] = position
    return t


def frame_from_world(position: Sequence[float], orientation: Sequence[float]) -> np.ndarray:
    """4x4 transform frame<-world for a frame whose world pose is (``position``, ``orientation``)."""
    r = matrix_from_quaternion(orientation)
    t = np.eye(4)
    t[:3, :3] = r.T
    t[:3, 3] = -r.T @ np.asarray(position, dtype=np.float64)
    return t


def transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def to_frame(points: np.ndarray, position: Sequence[float], orientation: Sequence[float]) -> np.ndarray:
    """World-frame (N, 3) points expressed in the frame at world pose (``position``, ``orientation``)."""
    return transform(points, frame_from_world(position, orientation))


def from_frame(points: np.ndarray, position: Sequence[float], orientation: Sequence[float]) -> np.ndarray:
    """Inverse of ``to_frame``: points given in that frame, back in the world frame."""
    return transform(points, pose_matrix(position, orientation))


def _matrix(m: Sequence[float]) -> np.ndarray:
    return np.asarray(m, dtype=np.float64).reshape(4, 4, order="F")


def depth_to_points(
    depth: np.ndarray, view_matrix: Sequence[float], proj_matrix: Sequence[float], near: float, far: float
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame (N, 3) float64 points of the valid pixels of a metric depth image, and their flat pixel
    indices (row-major, into ``depth.ravel()``). Non-finite, non-positive, nearer-than-near and far-plane pixels
    are dropped. Pixel (row, col) is sampled where TinyRenderer samples it: at integer coordinates of the
    bottom-up image, not at pixel centres (measured: exact on a box's faces, 1.6 mm off with centres)."""
    h, w = depth.shape
    d = depth.ravel().astype(np.float64)
    valid = np.isfinite(d) & (d >= near) & (d < far * (1.0 - FAR_MARGIN))
    index = np.flatnonzero(valid)
    d = d[index]
    rows, cols = np.divmod(index, w)
    x_ndc = 2.0 * cols / w - 1.0
    y_ndc = 2.0 * (h - 1 - rows) / h - 1.0
    z_ndc = (far + near) / (far - near) - 2.0 * far * near / ((far - near) * d)
    clip = np.stack([x_ndc * d, y_ndc * d, z_ndc * d, d], axis=1)
    inverse = np.linalg.inv(_matrix(proj_matrix) @ _matrix(view_matrix))
    world = clip @ inverse.T
    return world[:, :3] / world[:, 3:4], index


@dataclass
class SensorNoise:
    """A depth sensor's imperfections: Gaussian depth noise with sigma = ``sigma0 + sigma2 * depth**2`` (m), and
    each pixel dropped (set to 0, i.e. invalid) with probability ``dropout``; seeded, so reproducible."""

    sigma0: float = 0.0005
    sigma2: float = 0.0025
    dropout: float = 0.01
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def apply(self, depth: np.ndarray, far: float = np.inf) -> np.ndarray:
        """A noisy copy of a metric depth image (float32); pixels that see nothing (non-finite, <= 0, or at the
        ``far`` plane) stay as they were."""
        d = depth.astype(np.float64)
        seen = np.isfinite(d) & (d > 0) & (d < far * (1.0 - FAR_MARGIN))
        sigma = self.sigma0 + self.sigma2 * d * d
        noisy = np.where(seen, d + self.rng.standard_normal(d.shape) * sigma, d)
        if self.dropout > 0:
            noisy[seen & (self.rng.random(d.shape) < self.dropout)] = 0.0
        return noisy.astype(np.float32)
