"""A world server in this process, on a bus that is never opened: tests drive its handlers and its step loop
directly and read what it publishes by replacing ``server.bus.put``."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pybullet as p

from bus.config import BusConfig
from bus.session import Bus
from scenarios.schema import Scenario
from world.ik import IKSolver
from world.scene import build_scene
from world.server import WorldServer


@contextmanager
def served_world(scenario: Scenario, team: str) -> Iterator[WorldServer]:
    """The scenario's world (no cameras) served in-process; its simulation and planner closed afterwards."""
    client = p.connect(p.DIRECT)
    ik = None
    try:
        scene = build_scene(scenario, client)
        ik = IKSolver(scene)
        yield WorldServer(scene, ik, Bus(BusConfig(), team))
    finally:
        if ik is not None:
            ik.close()
        p.disconnect(client)
