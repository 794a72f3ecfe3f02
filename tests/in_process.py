"""A world in this process: a built scene with its planner (``built_scene``), or a world server on a bus that is
never opened (``served_world``), whose handlers and step loop tests drive directly, reading what it publishes by
replacing ``server.bus.put``."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pybullet as p

from bus.config import BusConfig
from bus.session import Bus
from scenarios.schema import Scenario
from world.ik import IKSolver
from world.scene import Scene, build_scene
from world.server import WorldServer


@contextmanager
def built_scene(scenario: Scenario) -> Iterator[tuple[Scene, IKSolver]]:
    """The scenario's scene in a private DIRECT client and an IK solver on it; both closed afterwards."""
    client = p.connect(p.DIRECT)
    scene = build_scene(scenario, client)
    ik = IKSolver(scene)
    try:
        yield scene, ik
    finally:
        ik.close()
        p.disconnect(client)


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
