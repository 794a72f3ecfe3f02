"""This teammate's side of the peer-node protocol: status exchange, timestamped claims, liveliness.

A thin shell around the pure parts (``TaskTree``, ``ClaimBook``, ``LamportClock``): it turns bus messages
into tree and claim-book updates and back. Robots use it; so do the protocol tests, without a world.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from agents.claims import ClaimBook, LamportClock, Stamp
from agents.tree import TaskTree
from bus.messages import MAX_CLOCK, Claim, ClaimReply, NodeEvent, NodeReport, PeerStatus, Release
from bus.session import Bus

log = logging.getLogger("hrteam.peer")
# No honest teammate's clock gets anywhere near this (it ticks once per message); a message past it is forged, and
# observing it would leave this teammate too little room to stamp its own messages within MAX_CLOCK.
CLOCK_HORIZON = MAX_CLOCK // 2


@dataclass(frozen=True)
class PeerTiming:
    """Wall-clock periods of the protocol (seconds) and how long a lost claim lowers a node's activation."""

    resend: float = 0.2
    full_status: float = 0.5
    join_wait: float = 10.0
    lower_cycles: int = 20


def apply_status(tree: TaskTree, msg: PeerStatus) -> None:
    """Fold a teammate's reported node states into ``tree``: its done and working nodes, and releases."""
    peer = msg.agent
    for node, doer in msg.done_by.items():
        b = tree.behaviors.get(node)
        if b is not None and not b.done:
            tree.set_done(node, doer)
    for r in msg.nodes:
        b = tree.behaviors.get(r.node)
        if b is None or b.done:
            continue
        if r.state == "done":
            tree.set_done(r.node, peer)
        elif r.state == "working" and b.working_by is None:
            tree.set_working(r.node, peer)
        elif r.state != "working" and b.working_by == peer:
            tree.clear_working(r.node, peer)


class PeerProtocol:
    """Keeps ``tree`` in step with the live teammates and decides, by claims, whether this teammate may work."""

    def __init__(
        self,
        me: str,
        tree: TaskTree,
        teammates: set[str],
        bus: Bus,
        timing: PeerTiming = PeerTiming(),
        sim_time: Callable[[], float] = lambda: 0.0,
        people: frozenset[str] = frozenset(),
    ) -> None:
        self.me = me
        self.people = people
        self.people_alive: set[str] = set()
        self.tree = tree
        self.teammates = teammates - {me}
        self.bus = bus
        self.keys = bus.keys
        self.timing = timing
        self.sim_time = sim_time
        self.clock = LamportClock()
        self.claims = ClaimBook(me)
        self.alive: set[str] = set()
        self.heard: set[str] = set()
        self.wake = asyncio.Event()
        self.claims_lost = 0
        self._reported: dict[str, str] = {}
        self._changed: set[str] = set()
        self._last_status: dict[str, int] = {}
        self._lost_to: dict[str, str] = {}
        self._heartbeat: asyncio.Task | None = None

    # ------------------------------------------------------------------ wiring
    def connect(self) -> None:
        k = self.keys
        self.bus.subscribe(k.claims(), Claim, self._on_claim)
        self.bus.subscribe(k.claim_replies_to(self.me), ClaimReply, self._on_reply)
        self.bus.subscribe(k.releases(), Release, self._on_release)
        self.bus.subscribe(k.statuses(), PeerStatus, self._on_status)
        self.bus.watch_alive(self._on_alive)

    async def join(self) -> None:
        """Announce this teammate (its liveliness token: alive means ready to work), wait a bounded time for every
        teammate and person to be alive, so a team starts together, then start the status heartbeat."""
        self.bus.declare_alive(self.me)
        deadline = time.monotonic() + self.timing.join_wait
        while (self.alive != self.teammates or self.people_alive != self.people) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        missing = (self.teammates - self.alive) | (self.people - self.people_alive)
        if missing:
            log.warning("%s: starting without %s", self.me, sorted(missing))
        self._heartbeat = asyncio.create_task(self._status_heartbeat())

    async def leave(self, linger: float) -> None:
        """Tell everyone the final state, give it ``linger`` seconds to arrive, stop the heartbeat."""
        self.emit_changes()
        self._publish_status(self._all_reports(), full=True)
        await asyncio.sleep(linger)
        if self._heartbeat is not None:
            self._heartbeat.cancel()

    # ------------------------------------------------------------------ inbound
    def _known(self, agent: str, node: str | None = None, clock: int = 0) -> bool:
        known = (
            agent != self.me and agent in self.teammates and (node is None or node in self.tree.behaviors)
            and clock <= CLOCK_HORIZON
        )
        if known:
            self.heard.add(agent)
        return known

    def claim_peers(self) -> set[str]:
        """Whom a claim must ask: every teammate seen alive, and every one heard from whose token has not yet
        arrived (it may already hold a grant from this teammate, so leaving it out could let both win)."""
        return self.alive | self.heard

    def _on_alive(self, agent: str, alive: bool) -> None:
        if agent in self.people:
            (self.people_alive.add if alive else self.people_alive.discard)(agent)
            return
        if agent not in self.teammates:
            return
        if alive:
            self.alive.add(agent)
            self._changed.update(self.tree.behaviors)
        else:
            self.alive.discard(agent)
            self.heard.discard(agent)
            self.claims.peer_left(agent)
            self._last_status.pop(agent, None)
            for name, b in self.tree.behaviors.items():
                if b.working_by == agent and not b.done:
                    log.warning("%s left while working on %s; it returns to the team", agent, name)
                    self.tree.clear_working(name, agent)
        self.wake.set()

    def _on_claim(self, msg: Claim, _key: str) -> None:
        if not self._known(msg.agent, msg.node, msg.clock):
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
            reason=reason,  # type: ignore[arg-type]
        )
        self.bus.publish(self.keys.claim_reply(msg.agent, self.me), reply)
        self.wake.set()

    def _on_reply(self, msg: ClaimReply, _key: str) -> None:
        if msg.to != self.me or not self._known(msg.agent, msg.node, msg.clock):
            return
        self.clock.observe(msg.clock)
        if not msg.granted:
            self._lost_to.setdefault(msg.node, f"{msg.agent} ({msg.reason})")
        self.claims.on_reply(msg.agent, msg.node, msg.claim_clock, msg.granted)
        self.wake.set()

    def _on_release(self, msg: Release, _key: str) -> None:
        if not self._known(msg.agent, msg.node, msg.clock):
            return
        self.clock.observe(msg.clock)
        self.claims.forget_peer_claim(msg.node, msg.agent, msg.claim_clock)
        self.wake.set()

    def _on_status(self, msg: PeerStatus, _key: str) -> None:
        peer = msg.agent
        if not self._known(peer, clock=msg.clock) or msg.clock < self._last_status.get(peer, -1):
            return
        self._last_status[peer] = msg.clock
        self.clock.observe(msg.clock)
        apply_status(self.tree, msg)
        self.wake.set()

    # ------------------------------------------------------------------ outbound
    def emit_changes(self, detail: dict[str, str] | None = None) -> None:
        """Publish a NodeEvent for every behavior whose state in this tree changed, then a status delta."""
        now = time.time()
        for name, b in self.tree.behaviors.items():
            state = self.tree.state_of(name, self.me)
            if self._reported.get(name) == state:
                continue
            self._reported[name] = state
            self._changed.add(name)
            event = NodeEvent(
                agent=self.me,
                node=name,
                state=state,
                wall_time=now,
                sim_time=self.sim_time(),
                by=b.done_by if state == "done" else None,
                detail=(detail or {}).get(name, ""),
            )
            self.bus.publish(self.keys.event(self.me), event)
        if self._changed:
            reports = [self._report(n) for n in sorted(self._changed)]
            self._changed.clear()
            self._publish_status(reports, full=False)

    def _report(self, name: str) -> NodeReport:
        b = self.tree.behaviors[name]
        return NodeReport(
            node=name,
            state=self.tree.state_of(name, self.me),
            activation_level=float(b.activation_level),
            activation_potential=float(b.activation_potential),
        )

    def _all_reports(self) -> list[NodeReport]:
        return [self._report(n) for n in self.tree.behaviors]

    def _publish_status(self, nodes: list[NodeReport], full: bool) -> None:
        done_by = {n: b.done_by for n, b in self.tree.behaviors.items() if b.done and b.done_by}
        msg = PeerStatus(agent=self.me, clock=self.clock.tick(), full=full, nodes=nodes, done_by=done_by)
        self.bus.publish(self.keys.status(self.me), msg)

    async def _status_heartbeat(self) -> None:
        while True:
            await asyncio.sleep(self.timing.full_status)
            self._publish_status(self._all_reports(), full=True)

    def _release(self, node: str, claim_clock: int) -> None:
        msg = Release(agent=self.me, node=node, clock=self.clock.tick(), claim_clock=claim_clock)
        self.bus.publish(self.keys.release(self.me), msg)

    # ------------------------------------------------------------------ the claim
    async def claim(self, node: str) -> bool:
        """Claim ``node`` from every live teammate, resending until each answers; True if this teammate won.

        On a win the node is marked working by this teammate before anyone else can be told otherwise; on a
        loss the claim is released and the node's activation lowered so that the update loop picks another.
        """
        stamp = self.claims.open_claim(node, self.clock.tick(), self.claim_peers())
        msg = Claim(agent=self.me, node=node, clock=stamp.clock)
        self.bus.publish(self.keys.claim(self.me), msg)
        self.emit_changes()
        deadline = time.monotonic() + self.timing.resend
        while (outcome := self.claims.outcome(node)) == "pending":
            self.wake.clear()
            try:
                await asyncio.wait_for(self.wake.wait(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                if self.claims.outcome(node) == "pending":
                    log.info("%s: resending claim on %s to %s", self.me, node, sorted(self.claims.missing(node)))
                    self.bus.publish(self.keys.claim(self.me), msg)
                deadline = time.monotonic() + self.timing.resend
        b = self.tree.behaviors[node]
        if outcome == "won" and self.tree.is_eligible(node):
            self.tree.set_working(node, self.me)
            self.claims.close_claim(node)
            self._lost_to.pop(node, None)
            self.emit_changes({node: "claim won"})
            return True
        self.claims.close_claim(node)
        self._release(node, stamp.clock)
        self.claims_lost += 1
        self.tree.lower_activation(node, self.timing.lower_cycles)
        b.active = False
        self.emit_changes({node: f"claim-lost to {self._lost_to.pop(node, 'a peer')}"})
        return False

    def finish(self, node: str, placed: bool, lower_cycles: int | None = None, detail: str = "") -> None:
        """End this teammate's work on ``node``: done for the whole team, or released back to it."""
        if placed:
            self.tree.set_done(node, self.me)
            self.emit_changes({node: "placed"})
            return
        self.tree.clear_working(node, self.me)
        self.tree.lower_activation(node, lower_cycles or self.timing.lower_cycles)
        self.emit_changes({node: f"failed: {detail}" if detail else "failed"})
        self._release(node, 0)
