"""Object detection from one camera frame: per labelled segmentation id, where the object is and how much of it shows.

The segmentation mask makes this exact per body (touching objects do not merge as they would with
clustering); everything is computed in one vectorised pass over the cloud, grouped by body id.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from perception.cloud import FAR_MARGIN

MIN_POINTS = 30


@dataclass(frozen=True)
class Detection:
    """One object as one frame sees it, in the frame of the points given (world for ``depth_to_points`` output).

    ``location`` is the centre of the visible points' axis-aligned box, which for the convex objects here is
    within ~1.5 cm of the true centre; ``centroid`` (mean of the visible surface) leans towards the camera by
    up to ~3 cm. ``seen`` is False (and the geometry NaN) when fewer than ``min_points`` pixels show it."""

    name: str
    body: int
    seen: bool
    pixels: int
    location: np.ndarray
    centroid: np.ndarray
    bbox_min: np.ndarray
    bbox_max: np.ndarray

    @property
    def extent(self) -> np.ndarray:
        return self.bbox_max - self.bbox_min


def _unseen(name: str, body: int, pixels: int) -> Detection:
    nan = np.full(3, np.nan)
    return Detection(name, body, False, pixels, nan, nan, nan, nan)


def detect_objects(
    points: np.ndarray, pixel_index: np.ndarray, seg: np.ndarray, labels: Mapping[str, str],
    min_points: int = MIN_POINTS,
) -> dict[str, Detection]:
    """Every labelled object (``labels``: body id string -> name) with its detection from ``points`` (N, 3) and
    their flat ``pixel_index`` into the segmentation image ``seg``; objects absent or too small are not seen."""
    bodies = np.array(sorted(int(b) for b in labels), dtype=np.int64)
    ids = seg.ravel()[pixel_index].astype(np.int64)
    mine = np.isin(ids, bodies)
    ids, pts = ids[mine], points[mine]
    order = np.argsort(ids, kind="stable")
    ids, pts = ids[order], pts[order]
    present, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    stats: dict[int, tuple[int, np.ndarray, np.ndarray, np.ndarray]] = {}
    if len(present):
        sums = np.add.reduceat(pts, starts, axis=0)
        mins = np.minimum.reduceat(pts, starts, axis=0)
        maxs = np.maximum.reduceat(pts, starts, axis=0)
        stats = {int(b): (int(n), s / n, mn, mx)
                 for b, n, s, mn, mx in zip(present, counts, sums, mins, maxs, strict=True)}
    out: dict[str, Detection] = {}
    for key, name in labels.items():
        body = int(key)
        if body not in stats or stats[body][0] < min_points:
            out[name] = _unseen(name, body, stats[body][0] if body in stats else 0)
        else:
            n, centroid, mn, mx = stats[body]
            out[name] = Detection(name, body, True, n, (mn + mx) / 2.0, centroid, mn, mx)
    return out


def visible_pixels(
    depth: np.ndarray, seg: np.ndarray, labels: Mapping[str, str], near: float, far: float
) -> dict[str, int]:
    """How many valid depth pixels (as ``perception.cloud.depth_to_points`` keeps them) show each labelled object:
    ``Detection.pixels`` without building the cloud, for a module deciding whether a frame is worth building."""
    d = np.asarray(depth).ravel()
    valid = np.isfinite(d) & (d >= near) & (d < far * (1.0 - FAR_MARGIN))
    ids = np.asarray(seg).ravel()[valid].astype(np.int64)
    ids = ids[ids >= 0]
    counts = np.bincount(ids) if len(ids) else np.zeros(0, dtype=np.int64)
    return {name: int(counts[int(key)]) if int(key) < len(counts) else 0 for key, name in labels.items()}
