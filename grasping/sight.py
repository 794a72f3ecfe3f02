"""What one camera's view of an object says about the space around it: seen free, or hidden behind what it saw.

An object that is not half-turn symmetric cannot be completed from a single view, so its grasps are judged on the
seen points alone, and a jaw that closes through space the camera could not see (behind the seen surface, as the
camera looks) may meet a hidden part of the object before the contact the cloud shows: its contact is unknown,
not good. ``View`` bins the crop by direction from the camera (bins about a pixel and a half wide, so the
crop's own pixels leave no holes) and keeps the nearest range in each; a point is seen free when nothing of the
object lies nearer along its direction. ``pad_certainty`` is the share of each jaw's sweep, from its contact to
its open position over the pad's face, that is seen free, the lesser of the two jaws'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from grasping.candidates import HandModel

Array = NDArray[np.float64]
# A point this much (m) behind the nearest seen surface along its direction is hidden by it: depth noise (1 mm)
# and a bin's slant across a surface stay within it.
BEHIND = 0.003
BIN_PIXELS = 1.5
# The sweep samples: fractions of the way from the contact to the open jaw, over a grid of the pad's face.
SWEEP = (0.5, 1.0)
FACE = 3


def pixel_pitch(proj_matrix: tuple[float, ...] | list[float], height: int) -> float:
    """A pixel's angular size (rad, at the image centre) of a camera with pybullet's column-major projection."""
    return 2.0 / (float(proj_matrix[5]) * height)


@dataclass(frozen=True)
class View:
    """One camera's view of one object: its position, the axes of a virtual pinhole image looking at the object,
    the bins' size (tangent units) and, per occupied bin, the nearest range the camera saw the object at."""

    camera: Array
    axes: Array
    bin: float
    keys: NDArray[np.int64]
    nearest: Array

    @staticmethod
    def of(points: Array, camera: Array, pitch: float) -> View:
        """The view of ``points`` (N x 3, any frame) from ``camera`` (same frame) with pixels ``pitch`` rad wide."""
        cam = np.asarray(camera, dtype=float)
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        forward = pts.mean(axis=0) - cam if len(pts) else np.array([1.0, 0.0, 0.0])
        forward /= max(float(np.linalg.norm(forward)), 1e-12)
        side = np.cross(forward, [0.0, 0.0, 1.0])
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, 1.0, 0.0])
        axes = np.stack([side, np.cross(side, forward), forward])
        view = View(cam, axes, BIN_PIXELS * pitch, np.zeros(0, dtype=np.int64), np.zeros(0))
        keys, ranges, ok = view._bins(pts)
        keys, ranges = keys[ok], ranges[ok]
        order = np.lexsort((ranges, keys))
        keys, ranges = keys[order], ranges[order]
        first = np.ones(len(keys), dtype=bool)
        first[1:] = keys[1:] != keys[:-1]
        return View(cam, axes, view.bin, keys[first], ranges[first])

    def _bins(self, points: Array) -> tuple[NDArray[np.int64], Array, NDArray[np.bool_]]:
        rel = points - self.camera
        local = rel @ self.axes.T
        ahead = local[:, 2] > 1e-6
        depth = np.where(ahead, local[:, 2], 1.0)
        ix = np.floor(local[:, 0] / depth / self.bin).astype(np.int64)
        iy = np.floor(local[:, 1] / depth / self.bin).astype(np.int64)
        return (ix << 32) + iy, np.linalg.norm(rel, axis=1), ahead

    def seen_free(self, points: Array) -> NDArray[np.bool_]:
        """Per point, whether the camera saw past it: no seen surface nearer along its direction."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        keys, ranges, ahead = self._bins(pts)
        at = np.clip(np.searchsorted(self.keys, keys), 0, max(len(self.keys) - 1, 0))
        hit = (self.keys[at] == keys) if len(self.keys) else np.zeros(len(keys), dtype=bool)
        nearest = np.where(hit, self.nearest[at] if len(self.keys) else np.inf, np.inf)
        return ahead & (ranges <= nearest + BEHIND)


def pad_certainty(view: View, centres: Array, rotations: Array, contact_a: Array, contact_b: Array,
                  hand: HandModel) -> Array:
    """Per hand (centres K x 3, rotations K x 3 x 3 in the view's frame; its contacts' y along its closing axis, side
    A the +y jaw's), the share of the jaws' sweeps ``view`` saw free: the lesser of the two jaws'. A jaw with no
    contact sweeps nothing and counts as seen."""
    k = len(centres)
    if k == 0:
        return np.zeros(0)
    lo, hi = hand.pad_window
    half_open = hand.max_opening / 2.0
    gx, gz = np.meshgrid(np.linspace(-0.4, 0.4, FACE) * hand.finger_width, np.linspace(lo, hi, FACE) + 0.0)
    face = np.column_stack([gx.ravel(), gz.ravel()])
    shares = []
    for contact, sign in ((contact_a, 1.0), (contact_b, -1.0)):
        reach = np.where(np.isfinite(contact), sign * contact, half_open)
        room = np.maximum(half_open - reach, 0.0)
        ys = sign * (reach[:, None] + np.asarray(SWEEP)[None, :] * room[:, None])  # K x S
        s, f = ys.shape[1], len(face)
        local = np.empty((k, s, f, 3))
        local[..., 0] = face[None, None, :, 0]
        local[..., 1] = ys[:, :, None]
        local[..., 2] = face[None, None, :, 1]
        world = np.einsum("kij,ksfj->ksfi", rotations, local) + centres[:, None, None, :]
        free = view.seen_free(world.reshape(-1, 3)).reshape(k, s * f)
        shares.append(free.mean(axis=1))
    return np.minimum(shares[0], shares[1])
