"""Depth images to point clouds, and the depth sensor's noise: pure numpy, vectorised, arrays in and arrays out.

Depth is metric (metres along the optical axis) as carried by camera frames on the bus; matrices are
pybullet's 16-float column-major view and projection matrices. Moving points between frames is
``world.geometry``'s (``to_frame`` and ``from_frame`` are also importable from here, where perception reads them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from world.geometry import from_frame, to_frame

__all__ = ["FAR_MARGIN", "SensorNoise", "depth_to_points", "from_frame", "to_frame"]

FAR_MARGIN = 1e-3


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
