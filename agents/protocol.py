"""One teammate's side of the peer protocol as a pure state machine: messages and the current time in, messages
to send out. No bus, no event loop, no clock read: ``agents.peer`` binds it to Zenoh, the wall clock and the
resend and status timers; the property tests drive many of them over a simulated network.

Rules (what ``PeerNode`` does with each input):

* A message is taken in only from a teammate other than me, about a behavior of the tree, with a clock within
  ``CLOCK_HORIZON``; its clock is observed before it is handled, and its sender counts as *heard*. Anything
  else is dropped and changes nothing.
* Claim ``(node, clock)`` from A: answered by ``ClaimBook.answer`` against my tree (the answer is cached per
  claim, so a resent or duplicated claim gets the same one), as a ``ClaimReply`` to A. A resend names the peers
  whose answers A still misses (``ask``); the others, whose answers A has, let it pass. A claim I grant is A's
  announced intention: I hold ``node`` out of my choice (``TaskTree.hold``), since a claim of mine on it would
  be stamped later and most likely lose, and choose among the rest, until A's claim is resolved as far as I
  can tell: a status from A, newer than the claim, reports ``node`` as anything but active (A works on it, has
  done it, or lost it), A claims again, or A leaves. (Even a lost claim's behavior is then almost always taken:
  among concurrent claims on one behavior the earliest is denied only for real progress.)
* ClaimReply to me: a denial remembers whom the claim was lost to (for the event's detail); the reply goes to
  ``ClaimBook.on_reply``, which ignores stale, duplicate and unknown replies. A reply to a claim not yet
  resent is a round-trip sample (``RoundTrip``, Karn's rule: a resent claim's replies are ambiguous).
* PeerStatus from A, unless older (by its clock) than the last status taken from A: folded into my tree by
  ``apply_status`` (A's done and working nodes, and A's releases).
* Liveliness: a teammate seen alive is asked on every claim from then on, and the next status delta covers the
  whole tree (it may have missed earlier ones). A teammate gone is no longer waited for (``peer_left``), its
  last status order is forgotten (a restart counts its clock from 0 again), and its unfinished work returns to
  the team. People's liveliness is only tracked, for ``waiting_for``.
* My claim on ``node``: a ``Claim`` stamped with a fresh tick, asked of ``claim_peers`` (every teammate alive,
  and every one heard from whose liveliness has not arrived yet); resent while pending after
  ``resend_after`` seconds: the measured round trip's timeout (smoothed mean + 4 deviations, never below the
  adapter's floor), doubled on every resend of the same claim up to a ceiling, and jittered by the seeded
  ``rng``, so a loaded team backs off instead of multiplying its load. Settled once not pending: won and still
  eligible in my tree, the node is marked working by me before the claim is closed; otherwise it counts as
  lost, its activation is lowered for ``lower_cycles`` update cycles and it is deactivated, so the update loop
  picks another, after ``hold_off`` (a seeded random share of the round trip, doubled for each claim lost in a
  row, for the adapter to wait, so teammates that lost together do not all choose again at once).
* Finishing: done for the whole team, or given back (working cleared, activation lowered); either way my status
  tells the team.
* Every change of a behavior's state in my tree (``emit_changes``) goes out as a ``NodeEvent`` (to the recorder).
  A status delta goes to the team when a change is news only I can tell (I started or stopped working on a
  behavior, or finished it, or a teammate came alive) and carries every change since the last one; what I
  merely learned from others (their work and what they finished) waits for the full status of the adapter's
  heartbeat, so one teammate's news is not echoed by every other (n^2 messages per change in a team of n). The
  heartbeat's period (``full_status_period``) grows with the team beyond ``HEARTBEAT_TEAM``, for the same reason.

Safety: two teammates never both work on conflicting behaviors while both are alive, by the claim rule whose
argument is in ``agents.claims``. It needs of this module exactly what it does: every received claim's clock
observed before the answer (``_known`` then ``observe``), an answer computed by ``ClaimBook.answer`` and never
changed, a claim's node marked working before its claim is closed (``settle_claim``), and every teammate that
may hold my grant asked (``claim_peers``). A claim completed because a teammate left is started only if my tree
still has the behavior eligible (the same check as any win). The resend period, the random hold-off, holding
a behavior a peer claimed and which status deltas go out change only *when* and *what* I claim and resend, never
an answer, a stamp or an outcome (an answer reads only my own tree and open claims, whatever my statuses said),
so the argument does not depend on them (the property tests drive them over the lossy network, with
and without holding).

Releases: the answer to a claim depends only on the answerer's own tree and open claims, never on the claims
it has seen from others, and a lost claim leaves nothing behind at its peers (a grant holds nothing; the later
claims it made lose are lost for good). So nothing needs telling that a claim was given up, and work given
back reaches the team in my status. The former ``Release`` message and the peers' claim book it fed were
read by nothing the rule needs (the book only by tests; a failed work's release even carried clock 0, which
the book ignored), and were removed.
"""

from __future__ import annotations

import logging
import random
from collections import Counter
from collections.abc import KeysView
from dataclasses import dataclass

from agents.claims import ClaimBook, ClaimOutcome, LamportClock, Stamp
from agents.tree import TaskTree
from bus.messages import MAX_CLOCK, Claim, ClaimReply, NodeEvent, NodeReport, PeerStatus

__all__ = ["CLOCK_HORIZON", "Moment", "Outbound", "PeerNode", "RoundTrip", "apply_status"]

log = logging.getLogger("hrteam.peer")
# No honest teammate's clock gets anywhere near this (it ticks once per message); a message past it is forged, and
# observing it would leave this teammate too little room to stamp its own messages within MAX_CLOCK.
CLOCK_HORIZON = MAX_CLOCK // 2
# Teammates up to which the full-status heartbeat keeps its base period (beyond, it grows with the team).
HEARTBEAT_TEAM = 8
_NONE_DONE: KeysView[str] = {}.keys()  # a peer not heard from has said nothing done
# After k claims lost in a row the hold-off spans 2**(k-1) round trips, at most 2**HOLD_OFF_DOUBLINGS.
HOLD_OFF_DOUBLINGS = 3

# What a PeerNode asks to send; the adapter maps each to its key: a Claim to this teammate's claim key, a
# ClaimReply to the claimant's reply key (``to``), a PeerStatus to its status key, a NodeEvent to its event key.
Outbound = Claim | ClaimReply | PeerStatus | NodeEvent
Inbound = Claim | ClaimReply | PeerStatus


@dataclass(frozen=True, slots=True)
class Moment:
    """The current time as the adapter read it, for the events: wall clock (s since the epoch) and simulated (s)."""

    wall_time: float
    sim_time: float


@dataclass(slots=True)
class RoundTrip:
    """The claim round trip as measured (RFC 6298's estimator, seconds): a retransmission timeout that follows
    the team's load instead of a fixed period; ``floor`` and ``ceiling`` bound it."""

    floor: float
    ceiling: float
    srtt: float | None = None
    rttvar: float = 0.0

    def sample(self, rtt: float) -> None:
        """One claim-to-reply time, from a claim not resent."""
        rtt = max(0.0, rtt)
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
            return
        self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
        self.srtt = 0.875 * self.srtt + 0.125 * rtt

    def timeout(self) -> float:
        """When to resend a claim first sent now."""
        if self.srtt is None:
            return self.floor
        return min(self.ceiling, max(self.floor, self.srtt + 4 * self.rttvar))


@dataclass(slots=True)
class _Sent:
    """My open claim's send time (wall s), its current resend period, and whether it was resent."""

    at: float
    period: float
    resent: bool = False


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


class PeerNode:
    """This teammate in the peer protocol: keeps ``tree`` in step with the team's messages and decides, by claims,
    whether this teammate may work. Every method returns at once; what to send piles up until ``take_outbound``."""

    def __init__(
        self,
        me: str,
        tree: TaskTree,
        teammates: set[str],
        people: frozenset[str] = frozenset(),
        lower_cycles: int = 20,
        *,
        resend_floor: float = 0.2,
        resend_ceiling: float = 2.0,
        rng: random.Random | None = None,
        intents: bool = True,
    ) -> None:
        """``resend_floor``/``resend_ceiling``: the resend period's bounds (s of the adapter's clock); ``rng``: the
        randomness of the resend jitter and the backoff after a loss (None: ``random.Random(me)``, seeded);
        ``intents``: hold a behavior out of my choice while a peer's claim on it that I granted is unresolved."""
        self.me = me
        self.people = people
        self.people_alive: set[str] = set()
        self.tree = tree
        self.teammates = teammates - {me}
        self.lower_cycles = lower_cycles
        self.intents = intents
        self._intents: dict[str, tuple[str, int]] = {}  # peer: (node, clock) of its claim I granted, unresolved
        self.round_trip = RoundTrip(resend_floor, resend_ceiling)
        self.rng = rng if rng is not None else random.Random(me)
        self.clock = LamportClock()
        self.claims = ClaimBook(me)
        self.alive: set[str] = set()
        self.heard: set[str] = set()
        self.claims_lost = 0
        self.settled = ""  # how my last settled claim ended, in words
        self.loss_reasons: Counter[str] = Counter()  # why my claims were lost: a denial's reason, or "yielded"
        self._outbox: list[Outbound] = []
        self._reported: dict[str, str] = {}
        self._changed: set[str] = set()
        self._news = False  # a change in _changed that only this teammate can tell (see emit_changes)
        self._losses_in_a_row = 0
        self._last_status: dict[str, int] = {}
        self._peer_done: dict[str, KeysView[str]] = {}  # peer: the behaviors its newest status says are done
        self._lost_to: dict[str, tuple[str, str]] = {}  # node: (the denier, its reason)
        self._sent: dict[str, _Sent] = {}

    def take_outbound(self) -> list[Outbound]:
        """The messages to send since the last call, in order; the adapter publishes every one."""
        out, self._outbox = self._outbox, []
        return out

    # ------------------------------------------------------------------ who is there
    def waiting_for(self) -> set[str]:
        """Teammates and people not yet seen alive (a team starts together, within a bounded wait)."""
        return (self.teammates - self.alive) | (self.people - self.people_alive)

    def claim_peers(self) -> set[str]:
        """Whom a claim must ask: every teammate seen alive, and every one heard from whose token has not yet
        arrived (it may already hold a grant from this teammate, so leaving it out could let both win)."""
        return self.alive | self.heard

    def on_alive(self, agent: str, alive: bool) -> bool:
        """``agent``'s liveliness came or went; True when it changed this teammate's view of the team."""
        if agent in self.people:
            (self.people_alive.add if alive else self.people_alive.discard)(agent)
            return False
        if agent not in self.teammates:
            return False
        if alive:
            self.alive.add(agent)
            self._changed.update(self.tree.behaviors)
            self._news = True
            return True
        self.alive.discard(agent)
        self.heard.discard(agent)
        self._intend(agent, None)
        self.claims.peer_left(agent)
        self._last_status.pop(agent, None)
        for name, b in self.tree.behaviors.items():
            if b.working_by == agent and not b.done:
                log.warning("%s left while working on %s; it returns to the team", agent, name)
                self.tree.clear_working(name, agent)
        return True

    # ------------------------------------------------------------------ inbound
    def receive(self, msg: Inbound, now: float | None = None) -> bool:
        """Take in a teammate's message (``now``: the adapter's clock, s, for the round trip); True when it was
        taken in (False: dropped, nothing changed)."""
        if isinstance(msg, Claim):
            return self.on_claim(msg)
        if isinstance(msg, ClaimReply):
            return self.on_reply(msg, now)
        return self.on_status(msg)

    def _known(self, agent: str, node: str | None = None, clock: int = 0) -> bool:
        known = (
            agent != self.me and agent in self.teammates and (node is None or node in self.tree.behaviors)
            and clock <= CLOCK_HORIZON
        )
        if known:
            self.heard.add(agent)
        return known

    def on_claim(self, msg: Claim) -> bool:
        if not self._known(msg.agent, msg.node, msg.clock) or (msg.ask and self.me not in msg.ask):
            return False
        self.clock.observe(msg.clock)
        granted, reason = self.claims.answer(
            msg.node,
            Stamp(msg.clock, msg.agent),
            done=lambda n: self.tree.behaviors[n].done,
            working_on=lambda n: self.tree.behaviors[n].working_by == self.me,
            conflicts=self.tree.conflicting,
        )
        if granted and self.intents:
            self._intend(msg.agent, msg.node, msg.clock)
        self._outbox.append(ClaimReply(
            agent=self.me,
            to=msg.agent,
            node=msg.node,
            clock=self.clock.tick(),
            claim_clock=msg.clock,
            granted=granted,
            reason=reason,
        ))
        return True

    def on_reply(self, msg: ClaimReply, now: float | None = None) -> bool:
        if msg.to != self.me or not self._known(msg.agent, msg.node, msg.clock):
            return False
        self.clock.observe(msg.clock)
        sent = self._sent.get(msg.node)
        stamp = self.claims.stamp(msg.node)
        if now is not None and sent is not None and not sent.resent and stamp is not None \
                and stamp.clock == msg.claim_clock:
            self.round_trip.sample(now - sent.at)
        if not msg.granted:
            self._lost_to.setdefault(msg.node, (msg.agent, msg.reason))
        self.claims.on_reply(msg.agent, msg.node, msg.claim_clock, msg.granted)
        return True

    def on_status(self, msg: PeerStatus) -> bool:
        peer = msg.agent
        if not self._known(peer, clock=msg.clock) or msg.clock < self._last_status.get(peer, -1):
            return False
        self._last_status[peer] = msg.clock
        self._peer_done[peer] = msg.done_by.keys()
        self.clock.observe(msg.clock)
        apply_status(self.tree, msg)
        intent = self._intents.get(peer)
        if intent is not None and msg.clock > intent[1]:
            for r in msg.nodes:
                if r.node == intent[0]:
                    if r.state != "active":
                        self._intend(peer, None)
                    break
        return True

    def _intend(self, peer: str, node: str | None, clock: int = 0) -> None:
        """``peer``'s unresolved claim is now on ``node`` (None: it has none): hold what it claims, release what
        no peer claims any more."""
        old = self._intents.pop(peer, None)
        if node is not None:
            self._intents[peer] = (node, clock)
            self.tree.hold(node)
        if old is not None and old[0] != node and all(n != old[0] for n, _ in self._intents.values()):
            self.tree.hold(old[0], False)

    # ------------------------------------------------------------------ outbound
    def emit_changes(self, at: Moment, detail: dict[str, str] | None = None) -> None:
        """A NodeEvent for every behavior whose state in this tree changed since last told, then a status delta of
        the changes so far if any is this teammate's news (see the module's rules)."""
        reported = self._reported
        for name, b, state in self.tree.behavior_states(self.me):
            previous = reported.get(name)
            if previous == state:
                continue
            reported[name] = state
            self._changed.add(name)
            if "working" in (state, previous) or (state == "done" and b.done_by == self.me):
                self._news = True
            self._outbox.append(NodeEvent(
                agent=self.me,
                node=name,
                state=state,
                wall_time=at.wall_time,
                sim_time=at.sim_time,
                by=b.done_by if state == "done" else None,
                detail=(detail or {}).get(name, ""),
            ))
        if self._changed and self._news:
            reports = [self._report(n) for n in sorted(self._changed)]
            self._changed.clear()
            self._news = False
            self._status(reports, full=False)

    def peers_caught_up(self) -> bool:
        """Whether every teammate alive has said it knows each behavior this tree knows done: leaving, I then owe
        no one my last status (it only repeats what they know)."""
        done = {n for n, b in self.tree.behaviors.items() if b.done}
        return all(done <= self._peer_done.get(peer, _NONE_DONE) for peer in self.alive)

    def full_status_period(self, base: float) -> float:
        """Seconds between my full statuses: ``base`` in a team of up to ``HEARTBEAT_TEAM``, longer in proportion
        beyond, so that what every teammate receives in full statuses stays bounded as the team grows (each is
        sent to every peer: n^2 otherwise)."""
        return base * max(1.0, (len(self.alive) + 1) / HEARTBEAT_TEAM)

    def full_status(self) -> None:
        """Every behavior's state in one status (the heartbeat, and the last word on leaving); it covers every
        change not yet sent."""
        self._changed.clear()
        self._news = False
        self._status([self._report(n) for n in self.tree.behaviors], full=True)

    def _report(self, name: str) -> NodeReport:
        b = self.tree.behaviors[name]
        return NodeReport(
            node=name,
            state=self.tree.state_of(name, self.me),
            activation_level=float(b.activation_level),
            activation_potential=float(b.activation_potential),
        )

    def _status(self, nodes: list[NodeReport], full: bool) -> None:
        done_by = {n: b.done_by for n, b in self.tree.behaviors.items() if b.done and b.done_by}
        self._outbox.append(PeerStatus(agent=self.me, clock=self.clock.tick(), full=full, nodes=nodes, done_by=done_by))

    # ------------------------------------------------------------------ the claim
    def open_claim(self, node: str, at: Moment) -> None:
        """Claim ``node`` from ``claim_peers``: the Claim, then the changes so far."""
        stamp = self.claims.open_claim(node, self.clock.tick(), self.claim_peers())
        self._sent[node] = _Sent(at.wall_time, self.round_trip.timeout())
        self._outbox.append(Claim(agent=self.me, node=node, clock=stamp.clock))
        self.emit_changes(at)

    def outcome(self, node: str) -> ClaimOutcome | None:
        """pending, won or lost for my open claim on ``node``; None when I hold none."""
        return self.claims.outcome(node)

    def resend_claim(self, node: str) -> bool:
        """The adapter's resend timer fired: the same Claim again while it is pending; True if resent."""
        stamp = self.claims.stamp(node)
        if stamp is None or self.claims.outcome(node) != "pending":
            return False
        log.info("%s: resending claim on %s to %s", self.me, node, sorted(self.claims.missing(node)))
        sent = self._sent.get(node)
        if sent is not None:
            sent.resent = True
            sent.period = min(self.round_trip.ceiling, 2 * sent.period)
        self._outbox.append(Claim(agent=self.me, node=node, clock=stamp.clock, ask=sorted(self.claims.missing(node))))
        return True

    def hold_off(self) -> float:
        """How long (s of the adapter's clock) to wait after a lost claim before choosing again: a seeded random
        share of the measured round trip, doubled for each claim lost in a row (up to ``HOLD_OFF_DOUBLINGS``
        times, never beyond the resend ceiling), so teammates that lost together do not all choose again at once,
        and each sees the claims and statuses of those that went before it."""
        srtt = self.round_trip.srtt
        if srtt is None or self._losses_in_a_row == 0:
            return 0.0
        span = srtt * 2 ** min(HOLD_OFF_DOUBLINGS, self._losses_in_a_row - 1)
        return self.rng.uniform(0.0, min(self.round_trip.ceiling, span))

    def resend_after(self, node: str) -> float:
        """How long (s of the adapter's clock) to wait for answers before resending my claim on ``node``: the
        measured round trip's timeout when first sent, doubled on every resend, jittered by up to a quarter."""
        sent = self._sent.get(node)
        period = sent.period if sent is not None else self.round_trip.timeout()
        return period * self.rng.uniform(1.0, 1.25)

    def settle_claim(self, node: str, at: Moment) -> bool:
        """Act on my claim's outcome (no longer pending); True if this teammate won and now works on ``node``."""
        outcome = self.claims.outcome(node)
        if outcome == "pending":
            raise ValueError(f"the claim on {node} is still pending")
        if outcome == "won" and self.tree.is_eligible(node):
            self.tree.set_working(node, self.me)
            self.claims.close_claim(node)
            self._sent.pop(node, None)
            self._lost_to.pop(node, None)
            self._losses_in_a_row = 0
            self.settled = "claim won"
            self.emit_changes(at, {node: self.settled})
            return True
        lost_to = self._lost_to.pop(node, None)
        self.loss_reasons["ineligible" if outcome == "won" else "yielded" if lost_to is None else lost_to[1]] += 1
        self.claims.close_claim(node)
        self._sent.pop(node, None)
        self.claims_lost += 1
        self._losses_in_a_row += 1
        self.tree.lower_activation(node, self.lower_cycles)
        self.tree.behaviors[node].active = False
        by = f"{lost_to[0]} ({lost_to[1]})" if lost_to is not None else "a peer"
        self.settled = f"claim-lost to {by}" if outcome == "lost" else "won, but no longer eligible"
        self.emit_changes(at, {node: f"claim-lost to {by}"})
        return False

    def finish(self, node: str, placed: bool, at: Moment, lower_cycles: int | None = None, detail: str = "") -> None:
        """End this teammate's work on ``node``: done for the whole team, or given back to it."""
        if placed:
            self.tree.set_done(node, self.me)
            self.emit_changes(at, {node: "placed"})
            return
        self.tree.clear_working(node, self.me)
        self.tree.lower_activation(node, lower_cycles or self.lower_cycles)
        self.emit_changes(at, {node: f"failed: {detail}" if detail else "failed"})
