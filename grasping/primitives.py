"""Area-uniform surface samples of the scenario's primitive shapes with their analytic outward normals.

Ground truth for tests and benchmarks: what a perfect sensor would see of a box, cylinder or sphere at a pose.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from scenarios.schema import ObjectSpec
from world.geometry import quat_to_matrix


def sample_box(size: Sequence[float], n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    sx, sy, sz = (float(v) for v in size)
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    u = rng.random((n, 3)) - 0.5
    pts = u * np.array([sx, sy, sz])
    axis = face // 2
    sign = np.where(face % 2 == 0, 1.0, -1.0)
    half = np.array([sx, sy, sz]) / 2.0
    pts[np.arange(n), axis] = sign * half[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return pts, normals


def sample_cylinder(diameter: float, height: float, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    r = diameter / 2.0
    side, cap = 2 * np.pi * r * height, np.pi * r * r
    kind = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
    phi = rng.random(n) * 2 * np.pi
    rad = np.where(kind == 0, r, r * np.sqrt(rng.random(n)))
    z = np.where(kind == 0, (rng.random(n) - 0.5) * height, np.where(kind == 1, height / 2, -height / 2))
    pts = np.column_stack([rad * np.cos(phi), rad * np.sin(phi), z])
    normals = np.where(
        (kind == 0)[:, None], np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)]),
        np.column_stack([np.zeros(n), np.zeros(n), np.where(kind == 1, 1.0, -1.0)]),
    )
    return pts, normals


def sample_sphere(diameter: float, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * diameter / 2.0, v


def sample_object(
    spec: ObjectSpec, n: int, rng: np.random.Generator,
    position: Sequence[float] = (0.0, 0.0, 0.0), orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` surface points (and unit normals) of ``spec``'s shape placed at ``position``/``orientation``."""
    if spec.shape == "box":
        pts, normals = sample_box(spec.size, n, rng)
    elif spec.shape == "cylinder":
        pts, normals = sample_cylinder(spec.size[0], spec.size[2], n, rng)
    else:
        pts, normals = sample_sphere(spec.size[0], n, rng)
    r = quat_to_matrix(orientation)
    return pts @ r.T + np.asarray(position, dtype=float), normals @ r.T


def true_normals(spec: ObjectSpec, points: np.ndarray, position: Sequence[float] = (0.0, 0.0, 0.0),
                 orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """The analytic outward normal of ``spec``'s surface at (the nearest surface feature to) each point."""
    r = quat_to_matrix(orientation)
    local = (np.asarray(points, dtype=float) - np.asarray(position, dtype=float)) @ r
    n = len(local)
    out = np.zeros((n, 3))
    if spec.shape == "sphere":
        out = local / np.maximum(np.linalg.norm(local, axis=1, keepdims=True), 1e-12)
    elif spec.shape == "box":
        half = np.asarray(spec.size) / 2.0
        axis = np.argmax(np.abs(local) / half, axis=1)
        out[np.arange(n), axis] = np.sign(local[np.arange(n), axis])
    else:
        rad, half_h = spec.size[0] / 2.0, spec.size[2] / 2.0
        radial = np.linalg.norm(local[:, :2], axis=1)
        on_side = radial / rad >= np.abs(local[:, 2]) / half_h
        out[on_side, :2] = local[on_side, :2] / np.maximum(radial[on_side, None], 1e-12)
        out[~on_side, 2] = np.sign(local[~on_side, 2])
    return out @ r.T
