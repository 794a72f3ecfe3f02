"""A continuous 0-100 grasp score for each candidate hand, from the cloud points its pads would touch.

For a hand pose h, the pads' closing region holds the object's chord; its two extreme layers (within
``HandModel.contact_depth`` of the outermost point on each side) are the contacts. Then

    antipodality   A(h) = min over both sides of max(0, 1 - (theta / theta_f)^2), where theta is the angle
                   between the side's mean outward normal and the direction the pad pushes from (+y / -y),
                   and theta_f the friction-cone half-angle (``FRICTION_CONE_DEG``): 1 for opposed flat
                   contacts, 0 at or outside the cone;
    enclosure      E(h) = the fraction of pad cells (a grid over both pads, cells ~1.5 point spacings wide)
                   holding at least one contact point: the enclosed points, normalised so that density
                   does not matter;
    quality        q(h) = A(h) * E(h), and q = 0 when the region is empty or the chord (between the two
                   contact layers' mean positions) wider than the jaws.

    grasp_score = 100 * mean of q over the nominal pose and four poses offset by +-``OFFSET`` along x and z,

so a grasp that only works when executed exactly scores lower than one that tolerates small position errors.
Given the camera's ``View`` of an object scored on what it saw (one not completed by symmetry), the score is
also scaled by how much of the jaws' sweeps the camera saw free (``grasping.sight.pad_certainty``): a contact
behind the seen surface is unknown, not good, and an unknown sweep is worth ``UNKNOWN_WORTH`` of a seen one (not
nothing: a hidden side is as likely clear as not, and zero made every grasp of a mesh seen from one side worthless).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasping.candidates import GraspCandidates, HandModel, SurfaceCloud, blocks, local_axes, segment_starts
from grasping.sight import View, pad_certainty

FRICTION_CONE_DEG = 25.0
OFFSET = 0.005
MAX_CELLS = (3, 4)


UNKNOWN_WORTH = 0.5  # of a seen-free jaw sweep, what an unseen one counts for

@dataclass
class GraspQuality:
    """Per-candidate score (0-100) and its terms at the nominal pose: antipodality, enclosure, robustness, and how
    much of the jaws' sweeps the camera saw (1 where the cloud is taken as the whole object)."""

    scores: np.ndarray
    antipodal: np.ndarray
    enclosure: np.ndarray
    robustness: np.ndarray
    contact_axes: np.ndarray
    certainty: np.ndarray



def _offsets(offset: float) -> list[tuple[float, float]]:
    return [(0.0, 0.0), (offset, 0.0), (-offset, 0.0), (0.0, offset), (0.0, -offset)]


def _cone_term(mean_normal: np.ndarray, push: np.ndarray, cone: float) -> np.ndarray:
    norm = np.linalg.norm(mean_normal, axis=1)
    cos = np.einsum("kj,kj->k", mean_normal, push) / np.maximum(norm, 1e-12)
    theta = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.where(norm > 0, np.clip(1.0 - (theta / cone) ** 2, 0.0, 1.0), 0.0)


@dataclass
class PadBand:
    """The cloud points that any of the offset pads can touch, as flat arrays: candidate index (sorted), point
    index and coordinates along that candidate's hand axes."""

    k: np.ndarray
    n: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    count: int

    @staticmethod
    def of(local: tuple[np.ndarray, np.ndarray, np.ndarray], hand: HandModel, margin: float) -> PadBand:
        lx, ly, lz = local
        lo, hi = hand.pad_window
        band = (np.abs(lx) <= hand.finger_width / 2.0 + margin) & (lz >= lo - margin) & (lz <= hi + margin)
        k, n = np.nonzero(band)
        return PadBand(k, n, lx[k, n], ly[k, n], lz[k, n], len(lx))

    @staticmethod
    def of_hands(points: np.ndarray, centres: np.ndarray, rotations: np.ndarray, hand: HandModel,
                 margin: float) -> PadBand:
        """``of`` the cloud ``points`` in the frames of the hands (centres Kx3, rotations Kx3x3), a block of
        hands at a time (``grasping.candidates.blocks``): the same band, without K x N arrays."""
        parts = []
        for rows in blocks(len(centres), len(points)):
            part = PadBand.of(local_axes(points, centres[rows], rotations[rows]), hand, margin)
            parts.append(PadBand(part.k + rows.start, part.n, part.x, part.y, part.z, len(centres)))
        if len(parts) == 1:
            return parts[0]
        k, n, x, y, z = (np.concatenate([getattr(b, f) for b in parts]) for f in ("k", "n", "x", "y", "z"))
        return PadBand(k, n, x, y, z, len(centres))


def _group_extreme(values: np.ndarray, k: np.ndarray, count: int, fill: float, high: bool,
                   starts: np.ndarray | None = None) -> np.ndarray:
    out = np.full(count, fill, dtype=np.float64)
    if len(values):
        starts = segment_starts(k) if starts is None else starts
        ufunc = np.maximum if high else np.minimum
        out[k[starts]] = ufunc.reduceat(values, starts)
    return out


def _both_sides(k: np.ndarray, side_a: np.ndarray, side_b: np.ndarray, count: int) -> np.ndarray:
    """Bins of the contact layers' points: 0..count-1 for side A's, count.. for side B's, each in its order, so
    that one ``np.bincount`` sums both sides' groups as it would each alone."""
    return np.concatenate([k[side_a], k[side_b] + count])


def _layer_means(bins: np.ndarray, y: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    mean = np.bincount(bins, weights=y, minlength=2 * count) / np.maximum(np.bincount(bins, minlength=2 * count), 1)
    return mean[:count], mean[count:]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(n > 0, v / np.maximum(n, 1e-12), 0.0)


def _side_normals(
    bins: np.ndarray, points: np.ndarray, normals: np.ndarray, count: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Each side's summed normals (K x 3 each)."""
    total = np.column_stack([
        np.bincount(bins, weights=np.ascontiguousarray(normals[:, c])[points], minlength=2 * count) for c in range(3)
    ])
    return total[:count], total[count:]


def pad_quality(
    band: PadBand,
    normals: np.ndarray,
    rotations: np.ndarray,
    hand: HandModel,
    spacing: float,
    dx: float = 0.0,
    dz: float = 0.0,
    cone_deg: float = FRICTION_CONE_DEG,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Antipodality A and enclosure E (each K) of the hands shifted by (dx, 0, dz) in their own frames, from
    the ``band`` of cloud points near their pads and the cloud's world ``normals`` (N x 3); and the contact
    axis (K x 3: side A's mean normal minus side B's, zero where the pads hold nothing valid)."""
    k = band.count
    bx, bz = band.x - dx, band.z - dz
    lo, hi = hand.pad_window
    on_pad = np.flatnonzero((np.abs(bx) <= hand.finger_width / 2.0) & (bz >= lo) & (bz <= hi))
    kk, y, px, pz = band.k[on_pad], band.y[on_pad], bx[on_pad], bz[on_pad]
    count = np.bincount(kk, minlength=k)
    starts = segment_starts(kk)
    y_hi = _group_extreme(y, kk, k, -np.inf, high=True, starts=starts)
    y_lo = _group_extreme(y, kk, k, np.inf, high=False, starts=starts)
    side_a = y >= y_hi[kk] - hand.contact_depth
    side_b = y <= y_lo[kk] + hand.contact_depth
    bins = _both_sides(kk, side_a, side_b, k)
    mean_a, mean_b = _layer_means(bins, np.concatenate([y[side_a], y[side_b]]), k)
    width = mean_a - mean_b
    valid = (count >= hand.min_pad_points) & (width <= hand.max_opening - hand.width_margin)
    y_axis = rotations[:, :, 1]
    cone = math.radians(cone_deg)
    points = band.n[on_pad]
    sum_a, sum_b = _side_normals(bins, np.concatenate([points[side_a], points[side_b]]), normals, k)
    normal_a, normal_b = _unit(sum_a), _unit(sum_b)
    a = np.minimum(_cone_term(normal_a, y_axis, cone), _cone_term(normal_b, -y_axis, cone))

    cell = max(1.5 * spacing, 1e-3)
    gx = int(min(max(round(hand.finger_width / cell), 1), MAX_CELLS[0]))
    gz = int(min(max(round(hand.pad_depth / cell), 1), MAX_CELLS[1]))
    cells = gx * gz
    ix = np.minimum(np.maximum(((px + hand.finger_width / 2.0) * (gx / hand.finger_width)).astype(np.int64), 0), gx - 1)
    iz = np.minimum(np.maximum(((pz - lo) * (gz / hand.pad_depth)).astype(np.int64), 0), gz - 1)
    key = kk * (2 * cells) + ix * gz + iz
    keys = np.concatenate([key[side_a], key[side_b] + cells])
    occupied = np.bincount(keys, minlength=k * 2 * cells).reshape(k, 2 * cells) > 0
    e = occupied.mean(axis=1)
    return np.where(valid, a, 0.0), np.where(valid, e, 0.0), np.where(valid[:, None], normal_a - normal_b, 0.0)


def grasp_quality(
    candidates: GraspCandidates,
    cloud: SurfaceCloud,
    hand: HandModel,
    offset: float = OFFSET,
    cone_deg: float = FRICTION_CONE_DEG,
    view: View | None = None,
) -> GraspQuality:
    """Score every candidate 0-100 (see the module docstring for the formula); with the camera's ``view`` of the
    object (in the cloud's frame), scaled by how much of the jaws' sweeps it saw."""
    k = len(candidates)
    if k == 0 or len(cloud) == 0:
        z = np.zeros(k)
        return GraspQuality(z, z.copy(), z.copy(), z.copy(), np.zeros((k, 3)), z.copy())
    rot = candidates.rotations
    band = PadBand.of_hands(cloud.points, candidates.centres, rot, hand, offset)
    qs = []
    a0 = e0 = np.zeros(k)
    axes = np.zeros((k, 3))
    for i, (dx, dz) in enumerate(_offsets(offset)):
        a, e, ax = pad_quality(band, cloud.normals, rot, hand, cloud.spacing, dx, dz, cone_deg)
        if i == 0:
            a0, e0, axes = a, e, ax
        qs.append(a * e)
    q = np.stack(qs)
    certainty = np.ones(k) if view is None else (
        UNKNOWN_WORTH + (1.0 - UNKNOWN_WORTH) * _certainty(band, candidates, hand, view))
    scores = 100.0 * q.mean(axis=0) * certainty
    nominal = q[0]
    robustness = np.where(nominal > 0, q[1:].mean(axis=0) / np.maximum(nominal, 1e-12), 0.0)
    return GraspQuality(
        scores=np.clip(scores, 0.0, 100.0), antipodal=a0, enclosure=e0, robustness=robustness, contact_axes=axes,
        certainty=certainty,
    )


def _certainty(band: PadBand, candidates: GraspCandidates, hand: HandModel, view: View) -> np.ndarray:
    """``pad_certainty`` of each hand at its nominal pose, its contacts the outermost points on its pads."""
    lo, hi = hand.pad_window
    on_pad = np.flatnonzero((np.abs(band.x) <= hand.finger_width / 2.0) & (band.z >= lo) & (band.z <= hi))
    kk, y = band.k[on_pad], band.y[on_pad]
    contact_a = _group_extreme(y, kk, band.count, -np.inf, high=True)
    contact_b = _group_extreme(y, kk, band.count, np.inf, high=False)
    return pad_certainty(view, candidates.centres, candidates.rotations, contact_a, contact_b, hand)


def best_grasp(scores: np.ndarray) -> int | None:
    """Index of the best-scoring candidate with a positive score, or None."""
    if len(scores) == 0:
        return None
    i = int(np.argmax(scores))
    return i if scores[i] > 0 else None
