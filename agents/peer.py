"""This teammate's side of the peer-node protocol on the bus: ``agents.protocol.PeerNode`` bound to Zenoh, the
wall clock and the resend and status timers.

The protocol's rules live in ``PeerNode`` (pure: messages and the time in, messages out); this shell subscribes
its handlers, publishes what it asks to send on the right keys, wakes whoever waits on the team's state, and
keeps time. Robots use it; so do the protocol tests and benchmarks, without a world.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from agents.claims import LamportClock
from agents.protocol import CLOCK_HORIZON, Moment, Outbound, PeerNode, apply_status
from agents.tree import TaskTree
from bus.messages import Claim, ClaimReply, NodeEvent, PeerStatus
from bus.session import Bus

LEAVE_FLUSH_WALL_S = 0.1  # a leaving teammate's last words get at least this long on the wire before it closes

__all__ = ["CLOCK_HORIZON", "PeerProtocol", "PeerTiming", "apply_status"]

log = logging.getLogger("hrteam.peer")


@dataclass(frozen=True)
class PeerTiming:
    """Wall-clock periods of the protocol (seconds) and how long a lost claim lowers a node's activation (update
    cycles). ``resend`` is the floor of the resend period, which otherwise follows the measured round trip and
    backs off up to ``resend_ceiling``."""

    resend: float = 0.2
    full_status: float = 0.5
    join_wait: float = 10.0
    lower_cycles: int = 20
    resend_ceiling: float = 2.0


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
        self.core = PeerNode(
            me, tree, teammates, people, timing.lower_cycles, resend_floor=timing.resend,
            resend_ceiling=timing.resend_ceiling,
        )
        self.bus = bus
        self.keys = bus.keys
        self.claim_log: Callable[[str], None] | None = None  # each claim's stamp, peers asked and outcome
        self.timing = timing
        self.sim_time = sim_time
        self.wake = asyncio.Event()
        self._heartbeat: asyncio.Task | None = None

    # ------------------------------------------------------------------ the protocol's state
    @property
    def me(self) -> str:
        return self.core.me

    @property
    def clock(self) -> LamportClock:
        return self.core.clock

    @property
    def claims_lost(self) -> int:
        return self.core.claims_lost

    def claim_peers(self) -> set[str]:
        """Whom a claim must ask (see ``PeerNode.claim_peers``)."""
        return self.core.claim_peers()

    def _now(self) -> Moment:
        return Moment(time.time(), self.sim_time())

    def _flush(self) -> None:
        for msg in self.core.take_outbound():
            self.bus.publish(self._key(msg), msg)

    def _key(self, msg: Outbound) -> str:
        if isinstance(msg, Claim):
            return self.keys.claim(self.me)
        if isinstance(msg, ClaimReply):
            return self.keys.claim_reply(msg.to, self.me)
        if isinstance(msg, PeerStatus):
            return self.keys.status(self.me)
        assert isinstance(msg, NodeEvent)
        return self.keys.event(self.me)

    def _taken(self, taken: bool) -> None:
        self._flush()
        if taken:
            self.wake.set()

    # ------------------------------------------------------------------ wiring
    def connect(self) -> None:
        k = self.keys
        self.bus.subscribe(k.claims(), Claim, self._on_claim)
        self.bus.subscribe(k.claim_replies_to(self.me), ClaimReply, self._on_reply)
        self.bus.subscribe(k.statuses(), PeerStatus, self._on_status)
        self.bus.watch_alive(self._on_alive)

    async def join(self) -> None:
        """Announce this teammate (its liveliness token: alive means ready to work), wait a bounded time for every
        teammate and person to be alive, so a team starts together, then start the status heartbeat."""
        self.bus.declare_alive(self.me)
        deadline = time.monotonic() + self.timing.join_wait
        while self.core.waiting_for() and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        missing = self.core.waiting_for()
        if missing:
            log.warning("%s: starting without %s", self.me, sorted(missing))
        self._heartbeat = asyncio.create_task(self._status_heartbeat())

    async def leave(self, linger: float) -> None:
        """Tell everyone the final state, give it up to ``linger`` seconds to arrive (less once every teammate
        alive has said it knows as much), stop the heartbeat."""
        self.core.emit_changes(self._now())
        self.core.full_status()
        self._flush()
        deadline = time.monotonic() + linger
        await asyncio.sleep(min(linger, LEAVE_FLUSH_WALL_S))
        while not self.core.peers_caught_up() and (left := deadline - time.monotonic()) > 0:
            self.wake.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.wake.wait(), left)
        if self._heartbeat is not None:
            self._heartbeat.cancel()

    async def _status_heartbeat(self) -> None:
        while True:
            await asyncio.sleep(self.core.full_status_period(self.timing.full_status))
            self.core.full_status()
            self._flush()

    # ------------------------------------------------------------------ inbound
    def _on_alive(self, agent: str, alive: bool) -> None:
        self._taken(self.core.on_alive(agent, alive))

    def _on_claim(self, msg: Claim, _key: str) -> None:
        self._taken(self.core.on_claim(msg))

    def _on_reply(self, msg: ClaimReply, _key: str) -> None:
        self._taken(self.core.on_reply(msg, time.time()))

    def _on_status(self, msg: PeerStatus, _key: str) -> None:
        self._taken(self.core.on_status(msg))

    # ------------------------------------------------------------------ outbound
    def emit_changes(self, detail: dict[str, str] | None = None) -> None:
        """Publish a NodeEvent for every behavior whose state in this tree changed, then a status delta."""
        self.core.emit_changes(self._now(), detail)
        self._flush()

    def publish_full_status(self) -> None:
        """Publish every behavior's state at once (what the heartbeat sends)."""
        self.core.full_status()
        self._flush()

    # ------------------------------------------------------------------ the claim
    async def claim(self, node: str) -> bool:
        """Claim ``node`` from every live teammate, resending until each answers; True if this teammate won.

        On a win the node is marked working by this teammate before anyone else can be told otherwise; on a
        loss the node's activation is lowered so that the update loop picks another, after ``hold_off``.
        """
        self.core.open_claim(node, self._now())
        stamp = self.core.claims.stamp(node)
        if self.claim_log is not None and stamp is not None:
            self.claim_log(f"claim {node} stamped ({stamp.clock}, {stamp.agent}), asking "
                           f"{', '.join(sorted(self.core.claims.missing(node))) or 'nobody'}")
        self._flush()
        deadline = time.monotonic() + self.core.resend_after(node)
        while self.core.outcome(node) == "pending":
            self.wake.clear()
            try:
                await asyncio.wait_for(self.wake.wait(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                self.core.resend_claim(node)
                self._flush()
                deadline = time.monotonic() + self.core.resend_after(node)
        won = self.core.settle_claim(node, self._now())
        if self.claim_log is not None:
            self.claim_log(f"claim {node}: {self.core.settled}")
        self._flush()
        if not won:
            await asyncio.sleep(self.core.hold_off())
        return won

    def finish(self, node: str, placed: bool, lower_cycles: int | None = None, detail: str = "") -> None:
        """End this teammate's work on ``node``: done for the whole team, or given back to it."""
        self.core.finish(node, placed, self._now(), lower_cycles, detail)
        self._flush()
