"""Where a mobile base drives: a ring around the table, stations on it, and paths along it that keep the base's
footprint out of the table's and out of every other base's. Pure numpy, shared by the world (which drives the
base), the grasp module (which judges reach from where the base will stand) and the robot (whose distance term is
the drive plus the reach).

The base keeps its heading along the ring's counter-clockwise tangent (driving backwards when it goes clockwise),
so one long side faces the table and the arm, mounted across it, reaches over the table. The ring is the table's
rectangle grown by the base's half-width and a clearance, its corners rounded; a footprint on it stays clear of
the table, and a path is only offered where every pose along it also stays ``CLEARANCE`` clear of the other bases
(tests/test_base_path.py checks both over random targets).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

CLEARANCE = 0.05  # m kept between the base's footprint and the table or another base
PATH_STEP = 0.02  # m between the poses a path is checked (and driven) at
REACH_SHARE = 0.75  # of the arm's wrist reach, the horizontal distance a station may leave to an object or goal:
# an arm at full stretch sags off its planned approach (a panda 0.69 m out pushed a teapot with a finger)
REACH_COST = 2.0  # m of driving a station's nearer reach (per m) is worth

Pose2 = tuple[float, float, float]  # x, y, heading (rad)


@dataclass(frozen=True, slots=True)
class Rect:
    """An axis-aligned rectangle (the table's footprint): centre and half extents, m."""

    cx: float
    cy: float
    hx: float
    hy: float


@dataclass(frozen=True, slots=True)
class Footprint:
    """A base's footprint: a rectangle centred on the base, ``half_length`` along its heading."""

    half_length: float
    half_width: float


@dataclass(frozen=True, slots=True)
class Disc:
    """Another base's footprint, as a disc."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True, slots=True)
class Ring:
    """The table's rectangle grown by ``offset``, corners rounded to radius ``offset``; arc length ``u`` runs
    counter-clockwise from the middle of the side nearest -y."""

    table: Rect
    offset: float

    @property
    def length(self) -> float:
        t = self.table
        return 4.0 * (t.hx + t.hy) + 2.0 * math.pi * self.offset

    def _pieces(self) -> list[tuple[str, float]]:
        t, r = self.table, self.offset
        q = 0.5 * math.pi * r
        return [("half-bottom", t.hx), ("arc", q), ("right", 2 * t.hy), ("arc", q), ("top", 2 * t.hx), ("arc", q),
                ("left", 2 * t.hy), ("arc", q), ("half-bottom", t.hx)]

    def at(self, u: float) -> Pose2:
        """The base's pose at arc length ``u`` (wrapped)."""
        t, r = self.table, self.offset
        u = u % self.length
        corners = ((t.hx, -t.hy), (t.hx, t.hy), (-t.hx, t.hy), (-t.hx, -t.hy))
        # straight sides: start point, direction; arcs: the corner they turn about, start angle
        starts = [((0.0, -t.hy - r), (1.0, 0.0)), None, ((t.hx + r, -t.hy), (0.0, 1.0)), None,
                  ((t.hx, t.hy + r), (-1.0, 0.0)), None, ((-t.hx - r, t.hy), (0.0, -1.0)), None,
                  ((-t.hx, -t.hy - r), (1.0, 0.0))]
        arc_start = {1: -0.5 * math.pi, 3: 0.0, 5: 0.5 * math.pi, 7: math.pi}
        arc_corner = {1: corners[0], 3: corners[1], 5: corners[2], 7: corners[3]}
        for i, (_, span) in enumerate(self._pieces()):
            if u <= span or i == 8:
                if i in arc_start:
                    a = arc_start[i] + u / r
                    cx, cy = arc_corner[i]
                    return t.cx + cx + r * math.cos(a), t.cy + cy + r * math.sin(a), a + 0.5 * math.pi
                (sx, sy), (dx, dy) = starts[i]  # type: ignore[misc]
                return t.cx + sx + dx * u, t.cy + sy + dy * u, math.atan2(dy, dx)
            u -= span
        raise AssertionError("unreachable")

    def project(self, x: float, y: float, samples: int = 720) -> float:
        """The arc length of the ring's point nearest (x, y): the nearest of ``samples``, then refined by golden
        section between its neighbours (to well under a millimetre)."""
        us = np.linspace(0.0, self.length, samples, endpoint=False)
        pts = np.array([self.at(float(u))[:2] for u in us])
        step = self.length / samples
        lo = float(us[int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))]) - step
        hi = lo + 2.0 * step

        def far(u: float) -> float:
            px, py, _ = self.at(u)
            return math.hypot(px - x, py - y)

        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(40):
            a, b = hi - g * (hi - lo), lo + g * (hi - lo)
            if far(a) < far(b):
                hi = b
            else:
                lo = a
        return ((lo + hi) / 2.0) % self.length


def ring_for(table: Rect, footprint: Footprint) -> Ring:
    """The ring a base with ``footprint`` drives on around ``table``: its half-width plus ``CLEARANCE`` out."""
    return Ring(table, footprint.half_width + CLEARANCE)


def corners(pose: Pose2, footprint: Footprint) -> NDArray[np.float64]:
    """The footprint's four corners (4x2) at ``pose``."""
    x, y, h = pose
    c, s = math.cos(h), math.sin(h)
    along, across = np.array([c, s]), np.array([-s, c])
    signs = ((1, 1), (1, -1), (-1, -1), (-1, 1))
    return np.array([[x, y] + a * footprint.half_length * along + b * footprint.half_width * across
                     for a, b in signs])


def _gap_to_rect(poly: NDArray[np.float64], rect: Rect) -> float:
    """Separation between a convex polygon and an axis-aligned rectangle along the best separating axis (<= 0:
    they overlap), by the separating-axis theorem over both shapes' edge normals."""
    box = np.array([[rect.cx - rect.hx, rect.cy - rect.hy], [rect.cx + rect.hx, rect.cy - rect.hy],
                    [rect.cx + rect.hx, rect.cy + rect.hy], [rect.cx - rect.hx, rect.cy + rect.hy]])
    best = -math.inf
    for shape in (poly, box):
        for i in range(len(shape)):
            edge = shape[(i + 1) % len(shape)] - shape[i]
            n = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            a, b = poly @ n, box @ n
            best = max(best, float(max(b.min() - a.max(), a.min() - b.max())))
    return best


def _gap_to_disc(poly: NDArray[np.float64], disc: Disc) -> float:
    """Distance from a convex polygon to a disc's rim (<= 0: they overlap)."""
    p = np.array([disc.x, disc.y])
    inside = True
    nearest = math.inf
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        e = b - a
        t = float(np.clip(np.dot(p - a, e) / np.dot(e, e), 0.0, 1.0))
        nearest = min(nearest, float(np.linalg.norm(p - (a + t * e))))
        if e[0] * (p - a)[1] - e[1] * (p - a)[0] < 0:
            inside = False
    return -disc.radius if inside else nearest - disc.radius


def clear(pose: Pose2, footprint: Footprint, table: Rect, others: Sequence[Disc], clearance: float = CLEARANCE
          ) -> bool:
    """Whether the footprint at ``pose`` keeps ``clearance`` from the table and from every other base (a
    hair's tolerance below the clearance, for poses the ring puts exactly at it)."""
    poly = corners(pose, footprint)
    tol = clearance - 1e-6
    return _gap_to_rect(poly, table) >= tol and all(_gap_to_disc(poly, d) >= tol for d in others)


def drive(ring: Ring, start: float, end: float, footprint: Footprint, others: Sequence[Disc],
          step: float = PATH_STEP) -> list[float] | None:
    """Arc lengths from ``start`` to ``end`` every ``step``, the shorter way round whose every pose is clear of
    ``others`` (the ring keeps the table clear); None when both ways are blocked."""
    forward = (end - start) % ring.length
    ways = sorted([forward, forward - ring.length], key=abs)
    for way in ways:
        n = max(1, int(math.ceil(abs(way) / step)))
        us = [start + way * i / n for i in range(n + 1)]
        if all(clear(ring.at(u), footprint, ring.table, others) for u in us):
            return us
    return None


@dataclass(frozen=True, slots=True)
class Station:
    """Where a mobile base stops to take one object to its goal: arc length, the drive there (m) and the arm's
    horizontal distance to the object from there (m)."""

    u: float
    travel: float
    reach: float


def arm_at(ring: Ring, u: float, mount: tuple[float, float]) -> tuple[float, float]:
    """Where the arm's base stands (x, y) with the mobile base at ``u``; ``mount`` is its place in the base's frame
    (forward, left)."""
    x, y, h = ring.at(u)
    c, s = math.cos(h), math.sin(h)
    return x + c * mount[0] - s * mount[1], y + s * mount[0] + c * mount[1]


def station(ring: Ring, footprint: Footprint, mount: tuple[float, float], reach: float, obj: Sequence[float],
            goal: Sequence[float], now: float, others: Sequence[Disc], samples: int = 240) -> Station | None:
    """The station from which the arm (horizontal reach ``reach``) reaches both ``obj`` and ``goal`` (x, y), clear
    of ``others`` and driven to from ``now``, that costs least: the drive plus ``REACH_COST`` times the farther of
    the two reaches (an arm at the edge of its reach grasps less surely, so a little more driving buys a nearer
    stand); None if there is none."""
    best: Station | None = None
    best_cost = math.inf
    for u in np.linspace(0.0, ring.length, samples, endpoint=False):
        ax, ay = arm_at(ring, float(u), mount)
        to_obj = math.hypot(obj[0] - ax, obj[1] - ay)
        farther = max(to_obj, math.hypot(goal[0] - ax, goal[1] - ay))
        if farther > reach:
            continue
        if not clear(ring.at(float(u)), footprint, ring.table, others):
            continue
        forward = (float(u) - now) % ring.length
        if min(forward, ring.length - forward) + REACH_COST * farther >= best_cost:
            continue  # even the shorter way round costs more than the best so far
        path = drive(ring, now, float(u), footprint, others)
        if path is None:
            continue
        travel = abs(path[-1] - path[0])
        if travel + REACH_COST * farther < best_cost:
            best, best_cost = Station(float(u), travel, to_obj), travel + REACH_COST * farther
    return best
