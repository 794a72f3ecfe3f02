"""Arms give way to each other: an arm whose job started later holds still while it is within ``CLEARANCE`` of
an arm whose job started earlier, so two arms working near each other do not knock what the other holds.

The paper's robots have no obstacle avoidance (its future work); this is the simplest rule that keeps the
earliest job always moving, so nothing deadlocks: the earliest job never waits, and every job ends.
"""

from __future__ import annotations

from collections.abc import Sequence

import pybullet as p

CLEARANCE = 0.15  # m between any links of two arms


def arms_near(client: int, a: int, b: int, clearance: float = CLEARANCE) -> bool:
    """Whether any link of arm body ``a`` comes within ``clearance`` of any link of arm body ``b``."""
    return bool(p.getClosestPoints(a, b, clearance, physicsClientId=client))


def holding(client: int, bodies_by_start: Sequence[tuple[str, int]], clearance: float = CLEARANCE) -> set[str]:
    """The robots that must hold this step: each near an arm listed before it (``bodies_by_start`` is in the
    order the jobs started)."""
    out: set[str] = set()
    for i, (name, body) in enumerate(bodies_by_start):
        if any(arms_near(client, body, earlier, clearance) for _, earlier in bodies_by_start[:i]):
            out.add(name)
    return out
