"""A robot teammate: its own copy of the task tree driven by an update loop, coordinating with peers by claims.

The process is a thin asyncio shell around pure parts: ``TaskTree`` (what may run), ``ClaimBook`` and
``LamportClock`` (who may run it), ``activation_potential`` (how much this robot wants it). Everything it
knows about the others arrives as bus messages; everything it knows about the world, from the world server.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import time
from dataclasses import dataclass

from agents.claims import ClaimBook, LamportClock, Stamp
from agents.metric import activation_potential, distance_metric
from agents.tree import TaskTree
from bus.config import BusConfig
from bus.messages import (
    Claim,
    ClaimReply,
    NodeEvent,
    NodeReport,
    PeerStatus,
    PickPlace,
    PickPlaceResult,
    Release,
    WorldState,
)
from bus.session import Bus
from grasping.nominal import nominal_grasp
from scenarios.schema import Scenario

log = logging.getLogger("hrteam.robot")


@dataclass(frozen=True)
class RobotTiming:
    """Wall-clock periods of the robot's loops (seconds)."""

    cycle: float = 0.05
    resend: float = 0.2
    full_status: float = 0.5
    join_wait: float = 10.0
    command_timeout: float = 600.0
    lower_cycles: int = 20
    linger: float = 1.0


class RobotTeammate:
    """One robot: update loop, claim protocol, pick-and-place through the world server."""

    def __init__(self, scenario: Scenario, name: str, bus: Bus, timing: RobotTiming = RobotTiming()) -> None:
        self.scenario = scenario
        self.me = name
        self.spec = scenario.robot(name)
        self.bus = bus
        self.keys = bus.keys
        self.timing = timing
        self.tree = TaskTree.from_spec(scenario.task)
        self.clock = LamportClock()
        self.claims = ClaimBook(name)
        self.teammates = {t.name for t in scenario.teammates if t.name != name}
        self.alive: set[str] = set()
        self.world: WorldState | None = None
        self.world_seen = asyncio.Event()
        self.wake = asyncio.Event()
        self._reported: dict[str, str] = {}
        self._changed: set[str] = set()
        self._last_status: dict[str, int] = {}
        self._results: dict[str, asyncio.Future[PickPlaceResult]] = {}
        self._request_ids = itertools.count(1)
        self._claim_detail: dict[str, str] = {}
        self.conflicts_lost = 0

    # ------------------------------------------------------------------ wiring
    def connect(self) -> None:
        k = self.keys
        self.bus.subscribe(k.world_state(), WorldState, self._on_world)
        self.bus.subscribe(k.world_reply(self.me), PickPlaceResult, self._on_result)
        self.bus.subscribe(k.claims(), Claim, self._on_claim)
        self.bus.subscribe(k.claim_replies_to(self.me), ClaimReply, self._on_reply)
        self.bus.subscribe(k.releases(), Release, self._on_release)
        self.bus.subscribe(k.statuses(), PeerStatus, self._on_status)
        self.bus.watch_alive(self._on_alive)
        self.bus.declare_alive(self.me)

    # ------------------------------------------------------------------ inbound
    def _on_world(self, msg: WorldState, _key: str) -> None:
        if self.world is None or msg.seq > self.world.seq or msg.sim_time < self.world.sim_time:
            self.world = msg
            self.world_seen.set()

    def _on_result(self, msg: PickPlaceResult, _key: str) -> None:
        fut = self._results.get(msg.request_id)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    def _on_alive(self, agent: str, alive: bool) -> None:
        if agent not in self.teammates:
            return
        if alive:
            self.alive.add(agent)
            self._changed.update(self.tree.behaviors)
        else:
            self.alive.discard(agent)
            self.claims.peer_left(agent)
            self._last_status.pop(agent, None)
            for name, b in self.tree.behaviors.items():
                if b.working_by == agent and not b.done:
                    log.warning("%s left while working on %s; it returns to the team", agent, name)
                    self.tree.clear_working(name, agent)
        self.wake.set()

    def _on_claim(self, msg: Claim, _key: str) -> None:
        if msg.agent == self.me or msg.agent not in self.teammates or msg.node not in self.tree.behaviors:
            return
        self.clock.observe(msg.clock)
        stamp = Stamp(msg.clock, msg.agent)
        self.claims.note_peer_claim(msg.node, stamp)
        granted, reason = self.claims.answer(
            msg.node,
            stamp,
            done=lambda n: self.tree.behaviors[n].done,
            working_on=lambda n: self.tree.behaviors[n].working_by == self.me,
            conflicts=self.tree.conflicting,
        )
        reply = ClaimReply(
            agent=self.me,
            to=msg.agent,
            node=msg.node,
            clock=self.clock.tick(),
            claim_clock=msg.clock,
            granted=granted,
            reason=reason,
        )
        self.bus.publish(self.keys.claim_reply(msg.agent, self.me), reply)
        if granted:
            self._claim_detail.setdefault(msg.node, f"granted to {msg.agent}")
        self.wake.set()

    def _on_reply(self, msg: ClaimReply, _key: str) -> None:
        if msg.to != self.me or msg.agent not in self.teammates:
            return
        self.clock.observe(msg.clock)
        if not msg.granted:
            self._claim_detail[msg.node] = f"claim lost to {msg.agent} ({msg.reason})"
        self.claims.on_reply(msg.agent, msg.node, msg.claim_clock, msg.granted)
        self.wake.set()

    def _on_release(self, msg: Release, _key: str) -> None:
        if msg.agent == self.me or msg.agent not in self.teammates or msg.node not in self.tree.behaviors:
            return
        self.clock.observe(msg.clock)
        self.claims.forget_peer_claim(msg.node, msg.agent)
        self.wake.set()

    def _on_status(self, msg: PeerStatus, _key: str) -> None:
        peer = msg.agent
        if peer == self.me or peer not in self.teammates:
            return
        if msg.clock < self._last_status.get(peer, -1):
            return
        self._last_status[peer] = msg.clock
        self.clock.observe(msg.clock)
        for node, doer in msg.done_by.items():
            b = self.tree.behaviors.get(node)
            if b is not None and not b.done:
                self.tree.set_done(node, doer)
                self._changed.add(node)
        for r in msg.nodes:
            b = self.tree.behaviors.get(r.node)
            if b is None or b.done:
                continue
            if r.state == "done":
                self.tree.set_done(r.node, peer)
            elif r.state == "working" and b.working_by is None:
                self.tree.set_working(r.node, peer)
            elif r.state != "working" and b.working_by == peer:
                self.tree.clear_working(r.node, peer)
            self._changed.add(r.node)
        self.wake.set()

    # ------------------------------------------------------------------ outbound
    def _sim_time(self) -> float:
        return self.world.sim_time if self.world is not None else 0.0

    def _emit_changes(self, detail: dict[str, str] | None = None) -> None:
        """Publish a NodeEvent for every behavior whose state in this robot's tree changed, and a status delta."""
        changed: list[NodeReport] = []
        now = time.time()
        for name, b in self.tree.behaviors.items():
            state = self.tree.state_of(name, self.me)
            if self._reported.get(name) != state:
                self._reported[name] = state
                self._changed.add(name)
                event = NodeEvent(
                    agent=self.me,
                    node=name,
                    state=state,
                    wall_time=now,
                    sim_time=self._sim_time(),
                    by=b.done_by if state == "done" else None,
                    detail=(detail or {}).get(name, ""),
                )
                self.bus.publish(self.keys.event(self.me), event)
        if self._changed:
            changed = [self._report(n) for n in sorted(self._changed)]
            self._changed.clear()
            self._publish_status(changed, full=False)

    def _report(self, name: str) -> NodeReport:
        b = self.tree.behaviors[name]
        return NodeReport(
            node=name,
            state=self.tree.state_of(name, self.me),
            activation_level=float(b.activation_level),
            activation_potential=float(b.activation_potential),
        )

    def _publish_status(self, nodes: list[NodeReport], full: bool) -> None:
        done_by = {n: b.done_by for n, b in self.tree.behaviors.items() if b.done and b.done_by}
        msg = PeerStatus(agent=self.me, clock=self.clock.tick(), full=full, nodes=nodes, done_by=done_by)
        self.bus.publish(self.keys.status(self.me), msg)

    async def _status_heartbeat(self) -> None:
        while True:
            await asyncio.sleep(self.timing.full_status)
            self._publish_status([self._report(n) for n in self.tree.behaviors], full=True)

    # ------------------------------------------------------------------ decisions
    def potentials(self) -> dict[str, float]:
        """Every behavior's activation potential for this robot, from the latest world state."""
        world = self.world
        if world is None or self.me not in world.effectors:
            return {}
        effector = world.effectors[self.me].pose.position
        out: dict[str, float] = {}
        for name, b in self.tree.behaviors.items():
            pose = world.objects.get(b.object)
            if pose is None:
                continue
            out[name] = activation_potential(distance_metric(effector, pose.position), None, self.scenario.metric)
        return out

    async def _claim(self, node: str) -> bool:
        """Claim ``node`` from every live peer; True if this robot may work on it."""
        stamp = self.claims.open_claim(node, self.clock.tick(), set(self.alive))
        msg = Claim(agent=self.me, node=node, clock=stamp.clock)
        self.bus.publish(self.keys.claim(self.me), msg)
        self._emit_changes()
        deadline = time.monotonic() + self.timing.resend
        while (outcome := self.claims.outcome(node)) == "pending":
            self.wake.clear()
            try:
                await asyncio.wait_for(self.wake.wait(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                if self.claims.outcome(node) == "pending":
                    log.info("resending claim on %s to %s", node, sorted(self.claims.missing(node)))
                    self.bus.publish(self.keys.claim(self.me), msg)
                deadline = time.monotonic() + self.timing.resend
        b = self.tree.behaviors[node]
        if outcome == "won" and not b.done and b.working_by is None:
            self.tree.set_working(node, self.me)
            self.claims.close_claim(node)
            self._emit_changes({node: "claim won"})
            return True
        self.claims.close_claim(node)
        self.bus.publish(
            self.keys.release(self.me), Release(agent=self.me, node=node, clock=self.clock.tick(), claim_clock=stamp.clock)
        )
        self.conflicts_lost += 1
        self.tree.lower_activation(node, self.timing.lower_cycles)
        b.active = False
        self._emit_changes({node: "claim-lost: " + self._claim_detail.pop(node, "lost")})
        return False

    async def _perform(self, node: str) -> bool:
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
            self.bus.publish(
                self.keys.world_command(self.me),
                PickPlace(request_id=rid, robot=self.me, object=b.object, grasp=grasp, goal=goal),
            )
            try:
                result = await asyncio.wait_for(fut, self.timing.command_timeout)
            finally:
                self._results.pop(rid, None)
            if result.outcome != "busy":
                break
            await asyncio.sleep(self.timing.resend)
        log.info("%s: %s -> %s %s", self.me, node, result.outcome, result.detail)
        return result.outcome == "placed"

    async def _work(self, node: str) -> None:
        placed = await self._perform(node)
        if placed:
            self.tree.set_done(node, self.me)
            self._emit_changes({node: "placed"})
        else:
            self.tree.clear_working(node, self.me)
            self.tree.lower_activation(node, self.timing.lower_cycles * 5)
            self._emit_changes({node: "failed"})
            self.bus.publish(
                self.keys.release(self.me), Release(agent=self.me, node=node, clock=self.clock.tick(), claim_clock=0)
            )

    async def _await_team(self) -> None:
        await self.world_seen.wait()
        deadline = time.monotonic() + self.timing.join_wait
        while self.alive != self.teammates and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self.alive != self.teammates:
            log.warning("starting without %s", sorted(self.teammates - self.alive))

    async def run(self) -> None:
        """Run the update loop until the whole task is done in this robot's tree."""
        await self._await_team()
        heartbeat = asyncio.create_task(self._status_heartbeat())
        try:
            while not self.tree.complete:
                choice = self.tree.update(self.potentials())
                self._emit_changes()
                if choice is not None and await self._claim(choice):
                    await self._work(choice)
                    continue
                self.wake.clear()
                try:
                    await asyncio.wait_for(self.wake.wait(), self.timing.cycle)
                except TimeoutError:
                    pass
            self._emit_changes()
            self._publish_status([self._report(n) for n in self.tree.behaviors], full=True)
            await asyncio.sleep(self.timing.linger)
        finally:
            heartbeat.cancel()


async def run(scenario: Scenario, name: str, bus_config: BusConfig, team: str, timing: RobotTiming = RobotTiming()) -> int:
    """Process entry: one bus session, one robot, closed on every exit path."""
    bus = Bus(bus_config, team).open()
    try:
        robot = RobotTeammate(scenario, name, bus, timing)
        robot.connect()
        await robot.run()
        log.info("%s: task complete (%d claims lost)", name, robot.conflicts_lost)
        return 0
    finally:
        bus.close()
