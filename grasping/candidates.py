"""6-DOF parallel-jaw grasp candidates sampled on one object's point cloud, with vectorised geometric rejection.

Pipeline (Open3D for the surface, numpy for the hand): voxel-downsample the crop, estimate normals with a
hybrid KD-tree search and orient them outward from the centroid, sample surface points, put the closing axis
along each sample's normal and the approach at several angles around it, push the hand in until the object
sits between the pads (or the palm would touch it), centre the jaws on the object's chord, then reject hands
whose closing region is empty, that would have to open wider than the gripper, whose fingers or palm
intersect the object or an obstacle, or that reach below the table. Poses follow ``grasping.nominal``'s
grasp-frame convention: columns x, y (closing), z (approach) of each rotation, centre between the fingertips.
Hands meet the cloud a block at a time (``blocks``), and only the points in each finger's slab are followed
past the first pass; the arithmetic is that of the dense hands x points formulation, so results are identical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from grasping.nominal import FINGERTIP_BEYOND, HAND_FRONT, HAND_HALF_THICKNESS

UP = np.array([0.0, 0.0, 1.0])
NORMAL_MAX_NN = 30
OBSTACLE_REACH = 0.16
_FAR = 1e30  # beyond any coordinate: what a masked-out value becomes before a row's min or max


@dataclass(frozen=True)
class HandModel:
    """A gripper as boxes in the grasp frame: two finger pads, the fingers they end, and the palm behind; the
    defaults are the panda hand's (``grasping.hands`` builds every model's).

    The chord the jaws must span is measured between the two contact layers (the points within
    ``contact_depth`` of the outermost point on each side, averaged), so that sensor noise on the extremes
    does not make a fitting object look too wide.
    """

    max_opening: float
    finger_width: float = 0.018
    finger_thickness: float = 0.01
    pad_depth: float = 0.02
    fingertip: float = FINGERTIP_BEYOND
    palm_front: float = HAND_FRONT
    palm_width: float = 0.20
    palm_thickness: float = 2.0 * HAND_HALF_THICKNESS
    palm_depth: float = 0.06
    wrist_thickness: float = 0.094
    wrist_width: float = 0.09
    wrist_depth: float = 0.05
    width_margin: float = 0.003
    contact_depth: float = 0.004
    palm_margin: float = 0.005
    table_clearance: float = 0.003
    min_pad_points: int = 3

    @property
    def pad_window(self) -> tuple[float, float]:
        """The pads' extent along the approach axis, relative to the grasp centre."""
        return self.fingertip - self.pad_depth, self.fingertip

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (4x3) and half extents (4x3) of the two fingers, the palm and the wrist behind it (which
        sets how high a sideways hand must stay above the table) in the grasp frame, jaws fully open."""
        half_open = self.max_opening / 2.0
        f_len = self.palm_front + self.fingertip
        f_z = self.fingertip - f_len / 2.0
        f_y = half_open + self.finger_thickness / 2.0
        centres = np.array([
            [0.0, f_y, f_z],
            [0.0, -f_y, f_z],
            [0.0, 0.0, -self.palm_front - self.palm_depth / 2.0],
            [0.0, 0.0, -self.palm_front - self.palm_depth - self.wrist_depth / 2.0],
        ])
        halves = np.array([
            [self.finger_width / 2.0, self.finger_thickness / 2.0, f_len / 2.0],
            [self.finger_width / 2.0, self.finger_thickness / 2.0, f_len / 2.0],
            [self.palm_thickness / 2.0, self.palm_width / 2.0, self.palm_depth / 2.0],
            [self.wrist_thickness / 2.0, self.wrist_width / 2.0, self.wrist_depth / 2.0],
        ])
        return centres, halves


@dataclass
class SurfaceCloud:
    """An object's downsampled surface: points, outward unit normals, centroid and mean point spacing."""

    points: np.ndarray
    normals: np.ndarray
    centroid: np.ndarray
    spacing: float

    def __len__(self) -> int:
        return len(self.points)


@dataclass
class GraspCandidates:
    """K grasp hypotheses as arrays: centres (Kx3), rotations (Kx3x3, columns x, y, z) and chord widths (K)."""

    centres: np.ndarray
    rotations: np.ndarray
    widths: np.ndarray
    rejected: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.centres)

    def take(self, index: np.ndarray) -> GraspCandidates:
        return GraspCandidates(self.centres[index], self.rotations[index], self.widths[index], dict(self.rejected))

    @staticmethod
    def empty(rejected: dict[str, int] | None = None) -> GraspCandidates:
        return GraspCandidates(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), dict(rejected or {}))


def _pcd(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))


def downsample(points: np.ndarray, max_points: int) -> np.ndarray:
    """Voxel-downsample ``points`` to at most about ``max_points`` (unchanged when already that sparse)."""
    if len(points) <= max_points:
        return points
    ext = np.ptp(points, axis=0) + 1e-3
    area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[2] * ext[0])
    voxel = math.sqrt(area / max_points) * 0.6
    pcd = _pcd(points)
    for _ in range(4):
        out = np.asarray(pcd.voxel_down_sample(voxel).points)
        if len(out) <= max_points * 1.15:
            return out
        voxel *= math.sqrt(len(out) / max_points)
    return out


def surface_cloud(points: np.ndarray, max_points: int = 1000, radius: float | None = None) -> SurfaceCloud:
    """Downsample a crop and estimate outward normals (hybrid KD-tree search, oriented away from the centroid)."""
    pts = downsample(np.asarray(points, dtype=np.float64), max_points)
    pcd = _pcd(pts)
    if len(pts) > 1:
        spacing = float(np.mean(np.asarray(pcd.compute_nearest_neighbor_distance())))
    else:
        spacing = 0.0
    r = radius if radius is not None else max(0.008, 2.5 * spacing)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=r, max_nn=NORMAL_MAX_NN))
    normals = np.asarray(pcd.normals).copy()
    centroid = pts.mean(axis=0) if len(pts) else np.zeros(3)
    if len(normals) == len(pts) and len(pts):
        inward = np.einsum("ij,ij->i", normals, pts - centroid) < 0
        normals[inward] *= -1.0
    else:
        normals = np.zeros_like(pts)
    return SurfaceCloud(points=pts, normals=normals, centroid=centroid, spacing=spacing)


def grasp_frames(closing: np.ndarray, num_approaches: int, up: np.ndarray = UP) -> np.ndarray:
    """Rotations (S x A x 3 x 3) with y = each closing axis and z at ``num_approaches`` angles around it,
    angle 0 being the most downward approach (so straight-down and horizontal approaches are always sampled)."""
    y = closing / np.linalg.norm(closing, axis=1, keepdims=True)
    down = -up / np.linalg.norm(up)
    a = down - (y @ down)[:, None] * y
    weak = np.linalg.norm(a, axis=1) < 0.1
    if np.any(weak):
        alt = np.array([1.0, 0.0, 0.0]) if abs(down[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        a[weak] = alt - (y[weak] @ alt)[:, None] * y[weak]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(y, a)
    theta = 2.0 * np.pi * np.arange(num_approaches) / num_approaches
    z = np.cos(theta)[None, :, None] * a[:, None, :] + np.sin(theta)[None, :, None] * b[:, None, :]
    yy = np.broadcast_to(y[:, None, :], z.shape)
    x = np.cross(yy, z)
    return np.stack([x, yy, z], axis=-1)


def local_axes(
    points: np.ndarray, origins: np.ndarray, rotations: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points' coordinates along each frame's x, y and z axes (three K x N float32 arrays), frame k
    having its origin at ``origins[k]`` and axes the columns of ``rotations[k]``."""
    p32 = np.ascontiguousarray(points, dtype=np.float32).T
    origins32 = origins.astype(np.float32)

    def along(c: int) -> np.ndarray:
        axis = rotations[:, :, c].astype(np.float32)
        offset = np.einsum("kj,kj->k", axis, origins32)
        out = axis @ p32
        out -= offset[:, None]
        return out

    return along(0), along(1), along(2)


def centre_on_chord(points: np.ndarray, position: np.ndarray, rotation: np.ndarray, hand: HandModel) -> np.ndarray:
    """``position`` moved along the grasp's closing axis (``rotation``'s y column) to the middle of the object's
    chord there: of the cloud ``points`` (one object's) the pads would sweep (within half a finger width of the
    jaws' plane, in the pads' depth, up to an opening either side), the midpoint of the two outermost. A grasp turned to
    the gripper's posture keeps its centre, which was centred across another axis: jaws that open only a few
    millimetres wider than the object then push it as they come in. Unchanged when the pads would hold nothing."""
    pos = np.asarray(position, dtype=float)
    rot = np.asarray(rotation, dtype=float)
    local = (np.asarray(points, dtype=float) - pos) @ rot
    lo, hi = hand.pad_window
    band = ((np.abs(local[:, 0]) <= hand.finger_width / 2.0) & (local[:, 2] >= lo) & (local[:, 2] <= hi)
            & (np.abs(local[:, 1]) <= hand.max_opening))
    if int(band.sum()) < 2 * hand.min_pad_points:
        return pos
    y = local[band, 1]
    return pos + 0.5 * (float(y.max()) + float(y.min())) * rot[:, 1]


def _masked_min(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per row, the least of ``values`` where ``mask`` (inf where none): a selection without branches, which a
    mask as irregular as a point cloud's would mispredict (``np.where`` costs several times as much)."""
    far = values.dtype.type(_FAR)
    out = (values + (~mask) * far).min(axis=-1)
    out[out >= far / 2] = np.inf
    return out


def _masked_max(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per row, the greatest of ``values`` where ``mask`` (-inf where none); see ``_masked_min``."""
    far = values.dtype.type(_FAR)
    out = (values - (~mask) * far).max(axis=-1)
    out[out <= -far / 2] = -np.inf
    return out


BLOCK_ELEMENTS = 1 << 16


def blocks(rows: int, columns: int) -> list[slice]:
    """Row ranges splitting a ``rows`` x ``columns`` array into blocks of about ``BLOCK_ELEMENTS``: each block's
    arrays stay in cache and its float32 matrix product stays on one BLAS thread (whose spinning siblings cost a
    busy machine more than they save). No block has one row, which BLAS would take through another kernel (one
    that rounds differently), unless the whole array has one."""
    if rows == 0:
        return [slice(0, 0)]
    step = max(2, BLOCK_ELEMENTS // max(columns, 1))
    starts = list(range(0, rows, step))
    if len(starts) > 1 and rows - starts[-1] < 2:
        starts.pop()
    return [slice(a, b) for a, b in zip(starts, starts[1:] + [rows], strict=True)]


def segment_starts(rows: np.ndarray) -> np.ndarray:
    """Where each run of equal values in the sorted ``rows`` starts."""
    if len(rows) == 0:
        return np.zeros(0, dtype=np.intp)
    change = np.empty(len(rows), dtype=bool)
    change[0] = True
    np.not_equal(rows[1:], rows[:-1], out=change[1:])
    return np.flatnonzero(change)


def segment_extreme(values: np.ndarray, rows: np.ndarray, starts: np.ndarray, count: int, high: bool) -> np.ndarray:
    """Per row (``rows`` sorted, one per value, its runs starting at ``starts``), the max (``high``) or min of its
    ``values``; -inf or inf (of the values' dtype) where a row has none, as ``_masked_max`` and ``_masked_min``
    give over a dense row."""
    out = np.full(count, -np.inf if high else np.inf, dtype=values.dtype)
    if len(values):
        out[rows[starts]] = (np.maximum if high else np.minimum).reduceat(values, starts)
    return out


def _in_boxes(
    lx: np.ndarray, ly: np.ndarray, lz: np.ndarray, cy: np.ndarray, t: np.ndarray, hand: HandModel, between: bool
) -> np.ndarray:
    """Per candidate, whether any of the points (coordinates K x N along each sample frame's axes) lie inside a
    finger or the palm of the hand centred at (0, cy, t); with ``between`` also inside the open jaws."""
    ly, lz = ly - cy[:, None], lz - t[:, None]
    ax, ay = np.abs(lx), np.abs(ly)
    half_open = hand.max_opening / 2.0
    finger_z = (lz >= -hand.palm_front) & (lz <= hand.fingertip)
    fx = ax <= hand.finger_width / 2.0
    hit = fx & finger_z & (ay >= half_open) & (ay <= half_open + hand.finger_thickness)
    hit |= (ax <= hand.palm_thickness / 2.0) & (ay <= hand.palm_width / 2.0) & (lz <= -hand.palm_front) & (
        lz >= -hand.palm_front - hand.palm_depth)
    if between:
        hit |= fx & finger_z & (ay < half_open)
    return hit.any(axis=-1)


def _blocked(points: np.ndarray, centres: np.ndarray, rotations: np.ndarray, hand: HandModel) -> np.ndarray:
    """Per hand (centres Kx3, rotations Kx3x3), whether any of ``points`` lies inside a finger, the palm or
    between the open jaws: ``_in_boxes`` with ``between``, a block of hands at a time."""
    out = np.zeros(len(centres), dtype=bool)
    for rows in blocks(len(centres), len(points)):
        zeros = np.zeros(rows.stop - rows.start, dtype=np.float32)
        out[rows] = _in_boxes(*local_axes(points, centres[rows], rotations[rows]), zeros, zeros, hand, between=True)
    return out


def lowest_point(centres: np.ndarray, rotations: np.ndarray, hand: HandModel, up: np.ndarray = UP) -> np.ndarray:
    """The height (along ``up``) of each hand's lowest finger or palm corner."""
    box_c, box_h = hand.boxes()
    rz = np.einsum("kji,j->ki", rotations, up)
    height = centres @ up
    low = box_c @ rz.T - (np.abs(rz) @ box_h.T).T
    return height + low.min(axis=0)


def generate_candidates(
    cloud: SurfaceCloud,
    hand: HandModel,
    rng: np.random.Generator,
    obstacles: np.ndarray | None = None,
    table_z: float | None = None,
    num_samples: int = 80,
    num_approaches: int = 8,
    up: np.ndarray = UP,
    sight_line: np.ndarray | None = None,
) -> GraspCandidates:
    """Sample hands on ``cloud`` and keep those that fit: non-empty closing region, chord within the opening,
    no finger or palm collision with the object or ``obstacles`` (Mx3), nothing below ``table_z``.

    ``sight_line`` (the camera's direction to the object, for a cloud of one view that is not completed): each
    sample also closes across it, along its normal with the sight line's part removed. The seen surface faces the
    camera, so its normals close along the sight line, where the far jaw's contact is hidden; across it both
    contacts lie on the outline the camera saw."""
    n = len(cloud)
    if n < hand.min_pad_points:
        return GraspCandidates.empty({"too few points": n})
    pick = rng.choice(n, size=min(num_samples, n), replace=False)
    closing, at = cloud.normals[pick], cloud.points[pick]
    if sight_line is not None:
        line = np.asarray(sight_line, dtype=float) / np.linalg.norm(sight_line)
        across = closing - (closing @ line)[:, None] * line
        wide = np.linalg.norm(across, axis=1) > 0.2
        closing, at = np.concatenate([closing, across[wide]]), np.concatenate([at, at[wide]])
    frames = grasp_frames(closing, num_approaches, up)
    s, a = frames.shape[:2]
    rotations = frames.reshape(s * a, 3, 3)
    origins = np.repeat(at, a, axis=0)

    if table_z is not None:
        origins = origins + lifted(origins, rotations, hand, table_z, up)[:, None] * rotations[:, :, 0]
    return fit_hands(cloud, hand, origins, rotations, obstacles, table_z, up)


def fit_hands(
    cloud: SurfaceCloud, hand: HandModel, origins: np.ndarray, rotations: np.ndarray,
    obstacles: np.ndarray | None = None, table_z: float | None = None, up: np.ndarray = UP,
) -> GraspCandidates:
    """Place one hand per orientation (rotations Kx3x3) with its x position at ``origins`` (Kx3): pushed in
    along z until the palm nearly touches the object (no deeper than its far side or the table allows),
    centred on the chord along y, then kept only if it passes every geometric check."""
    with np.errstate(invalid="ignore"):
        return _fit_hands(cloud, hand, obstacles, table_z, up, origins, rotations)


@dataclass
class _Block:
    """A block of hands (``rows``) and the cloud in their frames: dense coordinates (M x N float32), the points in
    each finger's slab (|x| within half a finger width) as flat indices, row and y, z, and what the first pass
    concluded per hand: chord centre ``cy0`` across the slab, push limits and whether any point beside the palm's
    footprint could still touch the palm."""

    rows: slice
    lx: np.ndarray
    ly: np.ndarray
    lz: np.ndarray
    flat: np.ndarray
    k: np.ndarray
    y: np.ndarray
    z: np.ndarray
    cy0: np.ndarray
    t_palm: np.ndarray
    t_far: np.ndarray
    outside: np.ndarray


def _first_pass(points: np.ndarray, origins: np.ndarray, rotations: np.ndarray, rows: slice, hand: HandModel) -> _Block:
    lx, ly, lz = local_axes(points, origins[rows], rotations[rows])
    m, n = lx.shape
    lo, hi = hand.pad_window
    ax = np.abs(lx)
    flat = np.flatnonzero(ax <= hand.finger_width / 2.0)
    k = flat // n
    y, z = ly.ravel()[flat], lz.ravel()[flat]
    starts = segment_starts(k)
    cy0 = 0.5 * (segment_extreme(y, k, starts, m, high=False) + segment_extreme(y, k, starts, m, high=True))
    t_far = segment_extreme(z, k, starts, m, high=True) - (lo + hi) / 2.0
    # The palm's footprint is the points within its half thickness in x and half width in y of cy0. Where the
    # rounded y - cy0 of a hand's lowest and highest y are both within the half width (rounding is monotonic),
    # so are every point's, and the footprint is all within the half thickness.
    wide = ax <= hand.palm_thickness / 2.0
    t_palm = _masked_min(lz, wide)
    outside = np.zeros(m, dtype=bool)
    half_width = hand.palm_width / 2.0
    within = (np.abs(ly.max(axis=1) - cy0) <= half_width) & (np.abs(ly.min(axis=1) - cy0) <= half_width)
    rest = np.flatnonzero(~within)
    if len(rest):
        footprint = wide[rest] & (np.abs(ly[rest] - cy0[rest, None]) <= half_width)
        t_palm[rest] = _masked_min(lz[rest], footprint)
        outside[rest] = (wide[rest] > footprint).any(axis=1)
    t_palm = t_palm + hand.palm_front - hand.palm_margin
    return _Block(rows, lx, ly, lz, flat, k, y, z, cy0, t_palm, t_far, outside)


def _contacts(block: _Block, t: np.ndarray, hand: HandModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per hand of ``block`` pushed to depth ``t``: points between the pads, and the mean y of each contact layer."""
    m, n = block.lx.shape
    lo, hi = hand.pad_window
    k = block.k
    on_pad = (block.z >= (t + lo)[k]) & (block.z <= (t + hi)[k])
    pk, py, pflat = k[on_pad], block.y[on_pad], block.flat[on_pad]
    count = np.bincount(pk, minlength=m)
    starts = segment_starts(pk)
    y_hi, y_lo = segment_extreme(py, pk, starts, m, high=True), segment_extreme(py, pk, starts, m, high=False)

    def layer_mean(side: np.ndarray) -> np.ndarray:
        dense = np.zeros(m * n, dtype=py.dtype)
        dense[pflat[side]] = py[side]  # summed over dense rows: the same float32 pairwise sums as before
        return dense.reshape(m, n).sum(axis=1) / np.maximum(np.bincount(pk[side], minlength=m), 1)

    y_a = layer_mean(py >= (y_hi - hand.contact_depth)[pk])
    y_b = layer_mean(py <= (y_lo + hand.contact_depth)[pk])
    return count, y_a, y_b


def _collides(block: _Block, alive: np.ndarray, cy: np.ndarray, t: np.ndarray, hand: HandModel) -> np.ndarray:
    """Which hands of ``block`` (those ``alive``) have a point of the cloud inside a finger or the palm.

    Fingers are checked on the slab's points only (no other point is within half a finger width). A point of the
    palm's footprint, as the first pass measured it, cannot be inside the palm (the push stopped ``palm_margin``
    short of the nearest one), so only hands with points outside it are checked in full."""
    m = len(alive)
    k = block.k
    with_k = alive[k]
    kk = k[with_k]
    ay = np.abs(block.y[with_k] - cy[kk])
    lz = block.z[with_k] - t[kk]
    half_open = hand.max_opening / 2.0
    finger = (lz >= -hand.palm_front) & (lz <= hand.fingertip) & (ay >= half_open) & (
        ay <= half_open + hand.finger_thickness)
    hit = np.zeros(m, dtype=bool)
    hit[kk[finger]] = True
    full = alive & (block.outside if hand.palm_margin > 1e-4 else True)
    rows = np.flatnonzero(full & ~hit)
    if len(rows):
        hit[rows] = _in_boxes(block.lx[rows], block.ly[rows], block.lz[rows], cy[rows], t[rows], hand, between=False)
    return hit


def _fit_hands(
    cloud: SurfaceCloud, hand: HandModel, obstacles: np.ndarray | None, table_z: float | None, up: np.ndarray,
    origins: np.ndarray, rotations: np.ndarray,
) -> GraspCandidates:
    parts = [_first_pass(cloud.points, origins, rotations, rows, hand) for rows in blocks(len(origins), len(cloud))]
    cy0 = np.concatenate([b.cy0 for b in parts])
    t = np.minimum(np.concatenate([b.t_palm for b in parts]), np.concatenate([b.t_far for b in parts]))
    if table_z is not None:
        t = np.minimum(t, _table_depth(origins, rotations, cy0, hand, table_z, up))

    fits = [_contacts(b, t[b.rows], hand) for b in parts]
    count = np.concatenate([f[0] for f in fits])
    y_a, y_b = np.concatenate([f[1] for f in fits]), np.concatenate([f[2] for f in fits])
    width = y_a - y_b
    cy = 0.5 * (y_a + y_b)

    rejected: dict[str, int] = {}
    empty = ~np.isfinite(t) | (count < hand.min_pad_points)
    rejected["empty closing region"] = int(empty.sum())
    alive = ~empty
    wide = alive & (width > hand.max_opening - hand.width_margin)
    rejected["too wide"] = int(wide.sum())
    alive &= ~wide

    hit = np.concatenate([_collides(b, alive[b.rows], cy[b.rows], t[b.rows], hand) for b in parts])
    rejected["collides with object"] = int(hit.sum())
    idx = np.flatnonzero(alive & ~hit)

    rot = rotations[idx]
    centres = origins[idx] + cy[idx, None] * rot[:, :, 1] + t[idx, None] * rot[:, :, 2]
    if obstacles is not None and len(obstacles) and len(idx):
        near = obstacles[np.linalg.norm(obstacles - cloud.centroid, axis=1) <= OBSTACLE_REACH + hand.palm_width / 2]
        if len(near):
            blocked = _blocked(downsample(near, 2000), centres, rot, hand)
            rejected["collides with obstacle"] = int(blocked.sum())
            keep = ~blocked
            idx, rot, centres = idx[keep], rot[keep], centres[keep]
    if table_z is not None and len(idx):
        below = lowest_point(centres, rot, hand, up) < table_z + hand.table_clearance
        rejected["below table"] = int(below.sum())
        keep = ~below
        idx, rot, centres = idx[keep], rot[keep], centres[keep]

    rot = canonical(rot, up)
    return GraspCandidates(centres=centres, rotations=rot, widths=width[idx].astype(np.float64), rejected=rejected)


def _table_depth(
    origins: np.ndarray, rotations: np.ndarray, cy: np.ndarray, hand: HandModel, table_z: float, up: np.ndarray
) -> np.ndarray:
    """The deepest push along each downward approach that keeps the whole hand above the table (inf otherwise)."""
    z_up = np.einsum("ki,i->k", rotations[:, :, 2], up)
    low = lowest_point(origins + np.nan_to_num(cy)[:, None] * rotations[:, :, 1], rotations, hand, up)
    room = low - (table_z + hand.table_clearance)
    down = z_up < -0.05
    return np.where(down, room / np.where(down, -z_up, 1.0), np.inf)


def lifted(
    origins: np.ndarray, rotations: np.ndarray, hand: HandModel, table_z: float, up: np.ndarray = UP,
) -> np.ndarray:
    """How far to slide each hand along its own x axis (the one closest to vertical in sideways grasps) so that
    nothing of it is below the table; zero where x is too far from vertical to help."""
    need = np.maximum(0.0, table_z + hand.table_clearance - lowest_point(origins, rotations, hand, up))
    x_up = np.einsum("ki,i->k", rotations[:, :, 0], up)
    helps = np.abs(x_up) > 0.5
    return np.where(helps, need / np.where(helps, x_up, 1.0), 0.0)


def canonical(rotations: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """Each parallel-jaw grasp turned half a turn about its approach where needed so that x points down-ish."""
    out = rotations.copy()
    flip = np.einsum("ki,i->k", rotations[:, :, 0], up) > 1e-9
    out[flip, :, 0] *= -1.0
    out[flip, :, 1] *= -1.0
    return out


def complete_by_half_turn(points: np.ndarray, up: np.ndarray = UP, top_band: float = 0.006) -> np.ndarray:
    """A single-view crop plus its copy turned half a turn about the vertical axis through the centre of its top
    (the points within ``top_band`` of its highest one, which an elevated camera sees whole): the hidden side of
    a box, cylinder or sphere standing on a table, so that both jaws' contacts can be judged."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return pts
    u = up / np.linalg.norm(up)
    height = pts @ u
    top = pts[height >= height.max() - top_band]
    centre = 0.5 * (top.min(axis=0) + top.max(axis=0))
    rel = pts - centre
    along = (rel @ u)[:, None] * u
    return np.concatenate([pts, centre + along - (rel - along)])
