"""The heterogeneity metric: activation potential = w1 * distance-metric + w2 * grasp-score.

Pure functions, recomputed every update cycle from the latest world state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from scenarios.schema import MetricSpec

MIN_DISTANCE = 0.05


def distance_metric(effector: Sequence[float], target: Sequence[float]) -> float:
    """Inverse Euclidean distance between the end effector and the object, floored at 5 cm so it stays finite."""
    return 1.0 / max(math.dist(effector, target), MIN_DISTANCE)


def activation_potential(distance: float, grasp_score: float | None, weights: MetricSpec) -> float:
    """Combine the two cues; with ``mode == "distance"`` (or no score yet) only the distance term counts."""
    potential = weights.w_distance * distance
    if weights.mode == "distance-and-grasp":
        potential += weights.w_grasp * (grasp_score or 0.0)
    return potential
