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
    return inverse_distance(math.dist(effector, target))


def inverse_distance(metres: float) -> float:
    """The distance term of a way ``metres`` long (a mobile manipulator's: its drive to the station plus its
    arm's reach from there), floored at 5 cm as ``distance_metric`` is."""
    return 1.0 / max(metres, MIN_DISTANCE)


def activation_potential(distance: float, grasp_score: float | None, weights: MetricSpec) -> float:
    """Combine the two cues; with ``mode == "distance"`` only the distance term counts.

    With ``distance-and-grasp`` a grasp score under ``min_grasp_score`` (no grasp survives the reachability
    and orientation filters, or the object is not seen) zeroes the potential: a robot that cannot grasp an
    object never takes it.
    """
    if weights.mode == "distance":
        return weights.w_distance * distance
    if not grasp_score or grasp_score <= 0 or grasp_score < weights.min_grasp_score:
        return 0.0
    return weights.w_distance * distance + weights.w_grasp * grasp_score
