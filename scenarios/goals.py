"""What counts as an object placed at its goal: the one rule the world, the robots' watch and people share.

Upright (a tipped cup at its goal is not a placed cup; spheres are exempt), resting on the table top, and within
the scenario's ``goal_tolerance`` of the goal in x, y.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from scenarios.schema import Scenario
from world.geometry import half_height, tilt_deg

__all__ = ["LIFTED", "REST_Z_TOL", "TILT_LIMIT_DEG", "at_goal", "goal_miss", "lifted", "rest_height", "tilt_deg",
           "upright"]

TILT_LIMIT_DEG = 25.0
REST_Z_TOL = 0.02
LIFTED = 0.03  # an object whose centre stands this far above its resting height is in a hand


def rest_height(scenario: Scenario, obj: str) -> float:
    """The z of ``obj``'s centre when it stands on the table."""
    return scenario.world.table_top + half_height(scenario.objects[obj])


def lifted(scenario: Scenario, obj: str, z: float) -> bool:
    """Whether ``obj`` with its centre at height ``z`` is held up off the table (``LIFTED``), in a hand."""
    return float(z) > rest_height(scenario, obj) + LIFTED


def upright(scenario: Scenario, obj: str, orientation: ArrayLike) -> bool:
    return scenario.objects[obj].rolls or tilt_deg(orientation) <= TILT_LIMIT_DEG


def goal_miss(scenario: Scenario, obj: str, position: ArrayLike) -> float:
    """Horizontal distance (m) from ``obj`` at ``position`` to its goal."""
    gx, gy = scenario.objects[obj].goal
    x, y = np.asarray(position, dtype=float)[:2]
    return math.hypot(float(x) - gx, float(y) - gy)


def at_goal(
    scenario: Scenario, obj: str, position: ArrayLike, orientation: ArrayLike, z_tol: float = REST_Z_TOL,
) -> bool:
    """``obj`` stands upright on the table within the goal tolerance of its goal."""
    return (
        goal_miss(scenario, obj, position) <= scenario.world.goal_tolerance
        and abs(float(np.asarray(position, dtype=float)[2]) - rest_height(scenario, obj)) < z_tol
        and upright(scenario, obj, orientation)
    )
