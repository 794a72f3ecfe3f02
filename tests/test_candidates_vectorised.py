"""The blockwise, sparse hand fitting and pad quality give exactly what the dense K x N formulation gives.

The reference below is the dense formulation they replaced (every hand against every point, ``np.where`` masks),
kept as the oracle: on clouds of the primitive shapes at random poses, small and large, with a table and
obstacles, the candidates (centres, rotations, widths, rejection counts) and every quality term must be equal,
not close, so that the seeded pipeline scores and chooses exactly as before.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasping import candidates as cand
from grasping import quality as qual
from grasping.candidates import GraspCandidates, HandModel, SurfaceCloud
from grasping.primitives import sample_box, sample_cylinder, sample_sphere

UP = np.array([0.0, 0.0, 1.0])
TABLE = 0.626


def _ref_local_axes(
    points: np.ndarray, origins: np.ndarray, rotations: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p32 = np.ascontiguousarray(points, dtype=np.float32).T

    def along(c: int) -> np.ndarray:
        axis = rotations[:, :, c].astype(np.float32)
        offset = np.einsum("kj,kj->k", axis, origins.astype(np.float32))
        return axis @ p32 - offset[:, None]

    return along(0), along(1), along(2)


def _ref_min(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask, values, np.inf).min(axis=-1)


def _ref_max(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask, values, -np.inf).max(axis=-1)


def _ref_fit_hands(  # noqa: C901 - the dense original, kept whole as the oracle
    cloud: SurfaceCloud, hand: HandModel, obstacles: np.ndarray | None, table_z: float | None,
    origins: np.ndarray, rotations: np.ndarray,
) -> GraspCandidates:
    lx, ly, lz = _ref_local_axes(cloud.points, origins, rotations)
    lo, hi = hand.pad_window
    slab = np.abs(lx) <= hand.finger_width / 2.0
    cy0 = 0.5 * (_ref_min(ly, slab) + _ref_max(ly, slab))
    footprint = (np.abs(lx) <= hand.palm_thickness / 2.0) & (np.abs(ly - cy0[:, None]) <= hand.palm_width / 2.0)
    t_palm = _ref_min(lz, footprint) + hand.palm_front - hand.palm_margin
    t_far = _ref_max(lz, slab) - (lo + hi) / 2.0
    t = np.minimum(t_palm, t_far)
    if table_z is not None:
        t = np.minimum(t, cand._table_depth(origins, rotations, cy0, hand, table_z, UP))
    pad = slab & (lz >= (t + lo)[:, None]) & (lz <= (t + hi)[:, None])
    count = pad.sum(axis=1)
    y_hi, y_lo = _ref_max(ly, pad), _ref_min(ly, pad)
    side_a = pad & (ly >= (y_hi - hand.contact_depth)[:, None])
    side_b = pad & (ly <= (y_lo + hand.contact_depth)[:, None])
    y_a = np.where(side_a, ly, 0.0).sum(axis=1) / np.maximum(side_a.sum(axis=1), 1)
    y_b = np.where(side_b, ly, 0.0).sum(axis=1) / np.maximum(side_b.sum(axis=1), 1)
    width = y_a - y_b
    cy = 0.5 * (y_a + y_b)
    rejected: dict[str, int] = {}
    empty = ~np.isfinite(t) | (count < hand.min_pad_points)
    rejected["empty closing region"] = int(empty.sum())
    alive = ~empty
    wide = alive & (width > hand.max_opening - hand.width_margin)
    rejected["too wide"] = int(wide.sum())
    alive &= ~wide
    idx = np.flatnonzero(alive)
    hit = cand._in_boxes(lx[idx], ly[idx], lz[idx], cy[idx], t[idx], hand, between=False)
    rejected["collides with object"] = int(hit.sum())
    idx = idx[~hit]
    rot = rotations[idx]
    centres = origins[idx] + cy[idx, None] * rot[:, :, 1] + t[idx, None] * rot[:, :, 2]
    if obstacles is not None and len(obstacles) and len(idx):
        reach = cand.OBSTACLE_REACH + hand.palm_width / 2
        near = obstacles[np.linalg.norm(obstacles - cloud.centroid, axis=1) <= reach]
        if len(near):
            near = cand.downsample(near, 2000)
            zeros = np.zeros(len(idx), dtype=np.float32)
            blocked = cand._in_boxes(*_ref_local_axes(near, centres, rot), zeros, zeros, hand, between=True)
            rejected["collides with obstacle"] = int(blocked.sum())
            idx, rot, centres = idx[~blocked], rot[~blocked], centres[~blocked]
    if table_z is not None and len(idx):
        below = cand.lowest_point(centres, rot, hand, UP) < table_z + hand.table_clearance
        rejected["below table"] = int(below.sum())
        idx, rot, centres = idx[~below], rot[~below], centres[~below]
    return GraspCandidates(centres, cand.canonical(rot, UP), width[idx].astype(np.float64), rejected)


def _ref_pad_quality(
    k: np.ndarray, n: np.ndarray, bx0: np.ndarray, by: np.ndarray, bz0: np.ndarray, normals: np.ndarray,
    rotations: np.ndarray, hand: HandModel, spacing: float, dx: float, dz: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    count_all = len(rotations)

    def extreme(values: np.ndarray, fill: float, high: bool) -> np.ndarray:
        out = np.full(count_all, fill, dtype=np.float64)
        if len(values):
            starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
            out[k[starts]] = (np.maximum if high else np.minimum).reduceat(values, starts)
        return out

    def layer_mean(side: np.ndarray) -> np.ndarray:
        return np.bincount(k[side], weights=by[side], minlength=count_all) / np.maximum(
            np.bincount(k[side], minlength=count_all), 1)

    def side_normal(side: np.ndarray) -> np.ndarray:
        total = np.column_stack([np.bincount(k[side], weights=normals[n[side], c], minlength=count_all)
                                 for c in range(3)])
        norm = np.linalg.norm(total, axis=1, keepdims=True)
        return np.where(norm > 0, total / np.maximum(norm, 1e-12), 0.0)

    bx, bz = bx0 - dx, bz0 - dz
    lo, hi = hand.pad_window
    pad = (np.abs(bx) <= hand.finger_width / 2.0) & (bz >= lo) & (bz <= hi)
    count = np.bincount(k[pad], minlength=count_all)
    y_hi = extreme(np.where(pad, by, -np.inf), -np.inf, True)
    y_lo = extreme(np.where(pad, by, np.inf), np.inf, False)
    side_a = pad & (by >= y_hi[k] - hand.contact_depth)
    side_b = pad & (by <= y_lo[k] + hand.contact_depth)
    valid = (count >= hand.min_pad_points) & (layer_mean(side_a) - layer_mean(side_b) <= hand.max_opening
                                              - hand.width_margin)
    normal_a, normal_b = side_normal(side_a), side_normal(side_b)
    cone = math.radians(qual.FRICTION_CONE_DEG)
    y_axis = rotations[:, :, 1]
    a = np.minimum(qual._cone_term(normal_a, y_axis, cone), qual._cone_term(normal_b, -y_axis, cone))
    cell = max(1.5 * spacing, 1e-3)
    gx = int(min(max(round(hand.finger_width / cell), 1), qual.MAX_CELLS[0]))
    gz = int(min(max(round(hand.pad_depth / cell), 1), qual.MAX_CELLS[1]))
    cells = gx * gz
    ix = np.minimum(np.maximum(((bx + hand.finger_width / 2.0) * (gx / hand.finger_width)).astype(np.int64), 0), gx - 1)
    iz = np.minimum(np.maximum(((bz - lo) * (gz / hand.pad_depth)).astype(np.int64), 0), gz - 1)
    key = k * (2 * cells) + ix * gz + iz
    keys = np.concatenate([key[side_a], key[side_b] + cells])
    e = (np.bincount(keys, minlength=count_all * 2 * cells).reshape(count_all, 2 * cells) > 0).mean(axis=1)
    return np.where(valid, a, 0.0), np.where(valid, e, 0.0), np.where(valid[:, None], normal_a - normal_b, 0.0)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _cloud(shape: str, size: float, points: int, seed: int) -> np.ndarray:
    """A primitive's surface standing on the table at a random pose, with a millimetre of noise."""
    rng = np.random.default_rng(seed)
    if shape == "box":
        pts, _ = sample_box((size, 0.7 * size, 1.3 * size), points, rng)
    elif shape == "cylinder":
        pts, _ = sample_cylinder(size, 1.5 * size, points, rng)
    else:
        pts, _ = sample_sphere(size, points, rng)
    pts = pts @ _rotation(rng).T
    pts += np.array([0.5, 0.1, TABLE - pts[:, 2].min() + 0.001])
    return pts + rng.normal(scale=0.001, size=pts.shape)


def _obstacles(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 100)
    pts, _ = sample_box((0.05, 0.05, 0.1), 400, rng)
    return pts + np.array([0.5 + rng.uniform(-0.12, 0.12), 0.1 + rng.uniform(-0.12, 0.12), TABLE + 0.05])


def _hands(cloud: SurfaceCloud, hand: HandModel, samples: int, table_z: float | None,
           seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``generate_candidates``'s sampled hand poses before fitting."""
    pick = np.random.default_rng(seed).choice(len(cloud), size=min(samples, len(cloud)), replace=False)
    frames = cand.grasp_frames(cloud.normals[pick], 8, UP)
    rotations = frames.reshape(-1, 3, 3)
    origins = np.repeat(cloud.points[pick], 8, axis=0)
    if table_z is not None:
        origins = origins + cand.lifted(origins, rotations, hand, table_z, UP)[:, None] * rotations[:, :, 0]
    return origins, rotations


CASES = [
    # shape, size (m), points, samples, opening (m), table, obstacles
    ("box", 0.05, 600, 80, 0.065, True, True),
    ("cylinder", 0.06, 1500, 120, 0.065, True, False),
    ("sphere", 0.07, 300, 200, 0.08, False, True),
    ("box", 0.3, 2500, 60, 0.08, True, True),  # wider than the palm's footprint: the full palm checks
    ("cylinder", 0.03, 40, 30, 0.065, True, False),  # a single block
    ("sphere", 0.05, 5, 5, 0.065, False, False),
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in CASES])
def test_fit_hands_and_quality_equal_the_dense_formulation(case: tuple, seed: int) -> None:
    shape, size, points, samples, opening, table, with_obstacles = case
    hand = HandModel(max_opening=opening)
    cloud = cand.surface_cloud(_cloud(shape, size, points, seed), 1000)
    table_z = TABLE if table else None
    obstacles = _obstacles(seed) if with_obstacles else None
    origins, rotations = _hands(cloud, hand, samples, table_z, seed)

    got = cand.fit_hands(cloud, hand, origins, rotations, obstacles, table_z, UP)
    with np.errstate(invalid="ignore"):
        want = _ref_fit_hands(cloud, hand, obstacles, table_z, origins, rotations)
    assert got.rejected == want.rejected
    for field in ("centres", "rotations", "widths"):
        assert np.array_equal(getattr(got, field), getattr(want, field)), field

    band = qual.PadBand.of_hands(cloud.points, got.centres, got.rotations, hand, qual.OFFSET)
    lx, ly, lz = _ref_local_axes(cloud.points, want.centres, want.rotations)
    lo, hi = hand.pad_window
    m = qual.OFFSET
    k, n = np.nonzero((np.abs(lx) <= hand.finger_width / 2.0 + m) & (lz >= lo - m) & (lz <= hi + m))
    for name, mine, theirs in (("k", band.k, k), ("n", band.n, n), ("x", band.x, lx[k, n]), ("y", band.y, ly[k, n]),
                               ("z", band.z, lz[k, n])):
        assert np.array_equal(mine, theirs), name
    for dx, dz in qual._offsets(qual.OFFSET):
        mine_q = qual.pad_quality(band, cloud.normals, got.rotations, hand, cloud.spacing, dx, dz)
        want_q = _ref_pad_quality(k, n, lx[k, n], ly[k, n], lz[k, n], cloud.normals, want.rotations, hand,
                                  cloud.spacing, dx, dz)
        for term, x, y in zip("AEN", mine_q, want_q, strict=True):
            assert np.array_equal(x, y), (term, dx, dz)
    assert len(got) > 0 or shape == "sphere" and points < 10 or size > 0.2


def test_blocks_cover_every_row_once_and_none_holds_one_row() -> None:
    for rows in (0, 1, 2, 3, 163, 164, 165, 1600, 1601):
        for columns in (1, 7, 400, 1000, 70000):
            parts = cand.blocks(rows, columns)
            covered = np.concatenate([np.arange(rows)[s] for s in parts])
            assert np.array_equal(covered, np.arange(rows))
            assert rows < 2 or all(s.stop - s.start >= 2 for s in parts)


def test_local_axes_of_a_block_equal_those_of_the_whole() -> None:
    """BLAS computes each element alike whatever the number of rows (two or more): what blocking rests on."""
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(700, 3)) * 0.05 + 0.6
    rotations = np.stack([_rotation(rng) for _ in range(300)])
    origins = rng.normal(size=(300, 3)) * 0.05 + 0.6
    whole = cand.local_axes(pts, origins, rotations)
    for rows in cand.blocks(300, 700):
        part = cand.local_axes(pts, origins[rows], rotations[rows])
        for a, b in zip(whole, part, strict=True):
            assert np.array_equal(a[rows], b)


def test_masked_extremes_equal_the_selections_they_replace() -> None:
    rng = np.random.default_rng(2)
    values = rng.normal(size=(50, 80)).astype(np.float32)
    mask = rng.random((50, 80)) < 0.3
    mask[:5] = False
    assert np.array_equal(cand._masked_min(values, mask), _ref_min(values, mask))
    assert np.array_equal(cand._masked_max(values, mask), _ref_max(values, mask))
    k, nn = np.nonzero(mask)
    starts = cand.segment_starts(k)
    assert np.array_equal(cand.segment_extreme(values[k, nn], k, starts, 50, high=False), _ref_min(values, mask))
    assert np.array_equal(cand.segment_extreme(values[k, nn], k, starts, 50, high=True), _ref_max(values, mask))
