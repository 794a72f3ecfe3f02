"""The mobile base's ring, stations and paths (``world.base_path``): over random tables, bases and targets, no
pose of a path the planner offers puts the base's footprint inside the table's or another base's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from world.base_path import (
    CLEARANCE,
    REACH_COST,
    Disc,
    Footprint,
    Rect,
    arm_at,
    clear,
    corners,
    drive,
    ring_for,
    station,
)

HUSKY = Footprint(half_length=0.51, half_width=0.35)
TABLE = Rect(0.0, 0.0, 0.75, 0.5)


def _inside_rect(points: np.ndarray, rect: Rect, margin: float) -> bool:
    """Whether any point is within ``margin`` (Euclidean) of the rectangle or inside it."""
    dx = np.maximum(np.abs(points[:, 0] - rect.cx) - rect.hx, 0.0)
    dy = np.maximum(np.abs(points[:, 1] - rect.cy) - rect.hy, 0.0)
    return bool(np.any(np.hypot(dx, dy) < margin))


def _footprint_samples(pose: tuple[float, float, float]) -> np.ndarray:
    """Points filling the footprint (its corners, edges and inside), independent of the planner's geometry."""
    c = corners(pose, HUSKY)
    s = np.linspace(0.0, 1.0, 9)
    a, b = np.meshgrid(s, s)
    return (c[0] + a.reshape(-1, 1) * (c[1] - c[0]) + b.reshape(-1, 1) * (c[3] - c[0]))


def test_the_ring_is_closed_and_its_poses_face_along_it() -> None:
    ring = ring_for(TABLE, HUSKY)
    start, end = ring.at(0.0), ring.at(ring.length - 1e-9)
    assert math.dist(start[:2], end[:2]) < 1e-6
    for u in np.linspace(0.0, ring.length, 200, endpoint=False):
        x, y, h = ring.at(float(u))
        nx, ny, _ = ring.at(float(u) + 0.001)
        assert math.dist((x, y), (nx, ny)) == pytest.approx(0.001, abs=1e-5)  # unit speed along u
        assert math.atan2(ny - y, nx - x) == pytest.approx(math.atan2(math.sin(h), math.cos(h)), abs=0.01)
        assert clear((x, y, h), HUSKY, TABLE, [])


@pytest.mark.timeout(60)
def test_no_path_the_planner_offers_enters_the_table_or_another_base() -> None:
    rng = np.random.default_rng(11)
    offered = 0
    for _ in range(25):
        table = Rect(float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2)), float(rng.uniform(0.4, 0.9)),
                     float(rng.uniform(0.3, 0.6)))
        ring = ring_for(table, HUSKY)
        others = []
        for _ in range(int(rng.integers(0, 3))):  # fixed arms at the table's edge, or another base farther out
            u = float(rng.uniform(0.0, ring.length))
            x, y, _h = ring.at(u)
            out = float(rng.uniform(-0.45, 0.3))
            cx, cy = table.cx, table.cy
            far = math.hypot(x - cx, y - cy)
            others.append(Disc(x + (x - cx) / far * out, y + (y - cy) / far * out, float(rng.uniform(0.1, 0.3))))
        start = float(rng.uniform(0.0, ring.length))
        if not clear(ring.at(start), HUSKY, table, others):
            continue
        for _ in range(5):
            path = drive(ring, start, float(rng.uniform(0.0, ring.length)), HUSKY, others)
            if path is None:
                continue
            offered += 1
            for u in path:
                pts = _footprint_samples(ring.at(u))
                assert not _inside_rect(pts, table, CLEARANCE - 1e-3), "the base entered the table's footprint"
                for d in others:
                    gap = np.hypot(pts[:, 0] - d.x, pts[:, 1] - d.y).min() - d.radius
                    assert gap > CLEARANCE - 0.01, "the base entered another base's footprint"
            assert all(abs(b - a) <= 0.021 for a, b in zip(path, path[1:], strict=False))
    assert offered > 40


def test_a_blocked_way_round_is_driven_the_other_way_and_both_blocked_is_none() -> None:
    ring = ring_for(TABLE, HUSKY)
    start, end = 0.0, 2.5  # from the -y side's middle round the +x end
    assert drive(ring, start, end, HUSKY, []) == pytest.approx(list(np.linspace(0.0, 2.5, 126)))
    x, y, _ = ring.at(1.3)
    blocker = Disc(x, y, 0.15)
    path = drive(ring, start, end, HUSKY, [blocker])
    assert path is not None and path[-1] < path[0], "went the long way, clockwise"
    x2, y2, _ = ring.at(ring.length - 2.0)
    assert drive(ring, start, end, HUSKY, [blocker, Disc(x2, y2, 0.15)]) is None


def test_a_station_reaches_object_and_goal_and_costs_least() -> None:
    ring = ring_for(TABLE, HUSKY)
    mount, reach = (0.0, 0.0), 0.7
    obj, goal = (0.55, 0.3), (0.6, -0.1)
    now = ring.project(-0.9, -0.9)
    st = station(ring, HUSKY, mount, reach, obj, goal, now, [])
    assert st is not None
    ax, ay = arm_at(ring, st.u, mount)
    assert math.hypot(obj[0] - ax, obj[1] - ay) <= reach and math.hypot(goal[0] - ax, goal[1] - ay) <= reach
    assert st.reach == pytest.approx(math.hypot(obj[0] - ax, obj[1] - ay))

    def cost(u: float) -> float | None:
        bx, by = arm_at(ring, u, mount)
        farther = max(math.hypot(obj[0] - bx, obj[1] - by), math.hypot(goal[0] - bx, goal[1] - by))
        if farther > reach:
            return None
        return min((u - now) % ring.length, (now - u) % ring.length) + REACH_COST * farther

    chosen = cost(st.u)
    assert chosen is not None
    for u in np.linspace(0, ring.length, 400):  # no station reaching both costs noticeably less
        other = cost(float(u))
        assert other is None or other > chosen - 0.05
    assert station(ring, HUSKY, mount, reach, (0.0, 0.0), goal, now, []) is None  # the table's middle: out of reach
