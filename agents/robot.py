"""A robot teammate: its own copy of the task tree driven by an update loop, performing behaviors in the world.

Each cycle it recomputes every behavior's activation potential from the latest world state, lets the tree
pick the best eligible behavior, claims it from its peers (``PeerProtocol``) and, when it wins, performs the
pick-and-place through the world server. A node is done only when the world reports the object at its goal.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
from dataclasses import dataclass

from agents.metric import activation_potential, distance_metric
from agents.peer import PeerProtocol, PeerTiming
from agents.tree import TaskTree
from bus.config import BusConfig
from bus.faults import FaultPlan
from bus.messages import PickPlace, PickPlaceResult, WorldState
from bus.session import Bus
from grasping.nominal import nominal_grasp
from scenarios.schema import Scenario

log = logging.getLogger("hrteam.robot")


@dataclass(frozen=True)
class RobotTiming:
    """Wall-clock periods of the robot's own loop (seconds)."""

    cycle: float = 0.05
    command_timeout: float = 600.0
    busy_retry: float = 0.2
    failed_lower_cycles: int = 100
    linger: float = 1.0


class RobotTeammate:
    """One robot: update loop, claims through its peer protocol, pick-and-place through the world server."""

    def __init__(
        self,
        scenario: Scenario,
        name: str,
        bus: Bus,
        timing: RobotTiming = RobotTiming(),
        peer_timing: PeerTiming = PeerTiming(),
    ) -> None:
        self.scenario = scenario
        self.me = name
        self.spec = scenario.robot(name)
        self.bus = bus
        self.keys = bus.keys
        self.timing = timing
        self.tree = TaskTree.from_spec(scenario.task)
        self.world: WorldState | None = None
        self.world_seen = asyncio.Event()
        teammates = {t.name for t in scenario.teammates}
        self.peers = PeerProtocol(name, self.tree, teammates, bus, peer_timing, sim_time=self._sim_time)
        self._results: dict[str, asyncio.Future[PickPlaceResult]] = {}
        self._request_ids = itertools.count(1)

    def connect(self) -> None:
        self.bus.subscribe(self.keys.world_state(), WorldState, self._on_world)
        self.bus.subscribe(self.keys.world_reply(self.me), PickPlaceResult, self._on_result)
        self.peers.connect()

    def _on_world(self, msg: WorldState, _key: str) -> None:
        if self.world is None or msg.seq > self.world.seq or msg.sim_time < self.world.sim_time:
            self.world = msg
            self.world_seen.set()

    def _on_result(self, msg: PickPlaceResult, _key: str) -> None:
        fut = self._results.get(msg.request_id)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    def _sim_time(self) -> float:
        return self.world.sim_time if self.world is not None else 0.0

    def potentials(self) -> dict[str, float]:
        """Every behavior's activation potential for this robot, from the latest world state."""
        world = self.world
        if world is None or self.me not in world.effectors:
            return {}
        effector = world.effectors[self.me].pose.position
        out: dict[str, float] = {}
        for name, b in self.tree.behaviors.items():
            pose = world.objects.get(b.object)
            if pose is not None:
                out[name] = activation_potential(distance_metric(effector, pose.position), None, self.scenario.metric)
        return out

    async def perform(self, node: str) -> bool:
        """Pick and place the behavior's object through the world server; True if the world saw it placed."""
        b = self.tree.behaviors[node]
        obj = self.scenario.objects[b.object]
        assert self.world is not None
        pose = self.world.objects[b.object]
        grasp = nominal_grasp(pose.position, pose.orientation, obj, self.spec.gripper, self.spec.base)
        goal = (obj.goal[0], obj.goal[1], self.scenario.world.table_top + obj.size[2] / 2)
        while True:
            rid = f"{self.me}-{next(self._request_ids)}"
            fut: asyncio.Future[PickPlaceResult] = asyncio.get_running_loop().create_future()
            self._results[rid] = fut
            cmd = PickPlace(request_id=rid, robot=self.me, object=b.object, grasp=grasp, goal=goal)
            self.bus.publish(self.keys.world_command(self.me), cmd)
            try:
                result = await asyncio.wait_for(fut, self.timing.command_timeout)
            finally:
                self._results.pop(rid, None)
            if result.outcome != "busy":
                break
            await asyncio.sleep(self.timing.busy_retry)
        log.info("%s: %s -> %s %s", self.me, node, result.outcome, result.detail)
        return result.outcome == "placed"

    async def run(self) -> None:
        """Run the update loop until the whole task is done in this robot's tree."""
        await self.world_seen.wait()
        await self.peers.join()
        while not self.tree.complete:
            choice = self.tree.update(self.potentials())
            self.peers.emit_changes()
            if choice is not None and await self.peers.claim(choice):
                placed = await self.perform(choice)
                self.peers.finish(choice, placed, self.timing.failed_lower_cycles)
                continue
            self.peers.wake.clear()
            try:
                await asyncio.wait_for(self.peers.wake.wait(), self.timing.cycle)
            except TimeoutError:
                pass
        await self.peers.leave(self.timing.linger)


async def run(
    scenario: Scenario, name: str, bus_config: BusConfig, team: str, faults: FaultPlan | None = None
) -> int:
    """Process entry: one bus session, one robot, the session closed on every exit path."""
    bus = Bus(bus_config, team, faults=faults).open()
    try:
        robot = RobotTeammate(scenario, name, bus)
        robot.connect()
        await robot.run()
        log.info("%s: task complete (%d claims lost)", name, robot.peers.claims_lost)
        return 0
    finally:
        bus.close()
