"""The timestamped claim rule: which teammate may start a behavior, decided without a central planner.

A teammate that wants to work on behavior ``X`` opens a *claim* stamped ``(clock, agent)`` from its
Lamport clock and asks every live peer. Each peer answers once per claim (answers are cached, so a
resent or duplicated claim gets the same answer) and denies when it is working on ``X``, has ``X``
done, works on or has done a behavior ``X`` conflicts with (another alternative of an OR), or holds an
open claim on ``X`` or a conflicting behavior with an *earlier* stamp. Otherwise it grants — and if it
holds a *later* claim on ``X`` or a conflicting behavior, that claim of its own is lost. The claimant
wins once every peer has granted; it loses on the first denial and backs off (lowers the behavior's
activation and picks another) instead of queueing as Ricart–Agrawala would. Nothing is released: an
answer depends only on the answerer's own tree and open claims, never on the claims it has seen from
others, so a lost claim leaves nothing at its peers to undo (no book of peers' claims is kept).

Safety: two teammates never both win claims on conflicting behaviors (the same behavior, or two
alternatives of one OR). Suppose claims ``C1`` by A and ``C2`` by B (A != B) both win, with stamp
``C1 < C2`` (stamps are totally ordered: clock, then agent id). B's win needs A's grant of ``C2``,
computed once, at some moment t, and cached. Consider A's state at t:

1. ``C1`` open and not lost: A holds an earlier open claim on a conflicting behavior, so it denies. ✗
2. ``C1`` open and already lost: lost is final, ``C1`` cannot win. ✗
3. ``C1`` not yet opened: A observed ``C2``'s clock on receiving it (every message's clock is
   observed before it is handled), so ``C1``, opened later, carries a larger clock: ``C1 > C2``. ✗
   (Even without that observation B could not win both ways: ``C1`` reaches B while ``C2`` is
   pending, and B, granting the earlier ``C1``, loses ``C2``; or after ``C2`` won, and B denies it as
   working. The clock is what makes the causally earlier claim the winner instead of both losing.)
4. ``C1`` already closed after winning: A marks the behavior working before it closes the claim,
   and stays working or done, so it denies "working"/"done"/"excluded". ✗ (A claim won but not
   yet closed is treated the same way.)

Every case contradicts, so at most one wins. Resends and duplicated, delayed or reordered replies
cannot change this: the answer to one (behavior, stamp) never changes, replies to a claim that is no
longer open (another clock) are ignored, and outcomes only move from pending to won or lost, once.

Liveliness: a teammate whose liveliness goes away is no longer waited for (``peer_left``) and the
answers given to its claims are forgotten. This trades a guarantee for progress: if it was in fact
still running (a network partition, not a crash) the two sides can no longer exclude each other, and
anything it did without telling anyone is unknown to the rest. So a claim completed by ``peer_left``
was won without that teammate's answer: start the behavior only if the tree (which has the lost
teammate's last status) still has it eligible. The peers passed to ``open_claim`` are the only ones
asked: a teammate not yet seen alive (still starting up) that is left out can win the same behavior,
so list every teammate that has not been seen to leave.

Liveness: among concurrent conflicting claims the earliest is denied only for real progress (someone
works on or has done a conflicting behavior), so some teammate advances; losers back off and retry.

What the argument does not depend on: *when* a teammate sends, resends or claims again. ``agents.protocol``
uses that freedom against claim storms (the resend period follows the measured round trip, doubles on each
resend of one claim and is jittered; a teammate that lost a claim waits a seeded random share of the round
trip, doubled for each loss in a row, before choosing again; a teammate that granted a claim holds that
behavior out of its choice until the claim is resolved, choosing another rather than a claim it would most
likely lose); none of it touches an answer, a stamp or an outcome, and a resend is the same claim (same stamp,
cached answers), asked only of the peers whose answers are missing (the others have answered that very stamp
already), so every case above holds unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

from bus.vocabulary import Reason

__all__ = ["Answer", "ClaimBook", "ClaimOutcome", "LamportClock", "Reason", "Stamp"]

ClaimOutcome = Literal["pending", "won", "lost"]
Answer = tuple[bool, Reason]


class LamportClock:
    """A Lamport logical clock: causally later events carry larger values, so claims can be ordered."""

    __slots__ = ("value",)

    def __init__(self, value: int = 0) -> None:
        if value < 0:
            raise ValueError("a Lamport clock starts at 0 or more")
        self.value = value

    def tick(self) -> int:
        """Advance for a local event (sending a claim, reply or status) and return the new value."""
        self.value += 1
        return self.value

    def observe(self, other: int) -> None:
        """Take in a received message's clock, so anything sent afterwards is stamped later than it."""
        if other > self.value:
            self.value = other

    def __repr__(self) -> str:
        return f"LamportClock({self.value})"


@dataclass(frozen=True, order=True, slots=True)
class Stamp:
    """A claim's timestamp; the total order (clock, then agent id) decides which of two claims is earlier."""

    clock: int
    agent: str


@dataclass(slots=True)
class _OpenClaim:
    """One of my claims: who must still answer, and its outcome (moves from pending once)."""

    stamp: Stamp
    peers: frozenset[str]
    waiting: set[str]
    outcome: ClaimOutcome = "pending"
    lost_because: str = ""


@dataclass(slots=True)
class _Answered:
    """My cached answer to one peer claim."""

    granted: bool
    reason: Reason


class ClaimBook:
    """My side of the claim rule: my open claims and their replies, and my cached answers to peers' claims.
    Pure bookkeeping: the caller sends and receives the messages."""

    __slots__ = ("me", "_open", "_answers")

    def __init__(self, me: str) -> None:
        self.me = me
        self._open: dict[str, _OpenClaim] = {}
        self._answers: dict[tuple[str, Stamp], _Answered] = {}

    # ------------------------------------------------------------------ my claims
    def open_claim(self, node: str, clock: int, peers: Iterable[str]) -> Stamp:
        """Start claiming ``node`` at Lamport time ``clock``; every listed peer must grant. With no peers
        it is won at once. A claim already open on ``node`` is replaced (its replies become stale)."""
        stamp = Stamp(clock, self.me)
        asked = frozenset(p for p in peers if p != self.me)
        claim = _OpenClaim(stamp, asked, set(asked))
        if not asked:
            claim.outcome = "won"
        self._open[node] = claim
        return stamp

    def on_reply(self, sender: str, node: str, claim_clock: int, granted: bool) -> None:
        """A peer's answer to my claim on ``node`` stamped ``claim_clock``; stale, unknown and duplicate replies are
        harmless."""
        claim = self._open.get(node)
        if claim is None or claim.stamp.clock != claim_clock or sender not in claim.peers:
            return
        if claim.outcome != "pending":
            return
        if granted:
            claim.waiting.discard(sender)
            if not claim.waiting:
                claim.outcome = "won"
        else:
            claim.outcome = "lost"
            claim.lost_because = f"denied by {sender}"

    def outcome(self, node: str) -> ClaimOutcome | None:
        """pending, won or lost for my open claim on ``node``; None when I hold none."""
        claim = self._open.get(node)
        return claim.outcome if claim is not None else None

    def stamp(self, node: str) -> Stamp | None:
        """The stamp of my open claim on ``node``, if any."""
        claim = self._open.get(node)
        return claim.stamp if claim is not None else None

    def lost_because(self, node: str) -> str:
        """Why my open claim on ``node`` was lost ("" while it is not)."""
        claim = self._open.get(node)
        return claim.lost_because if claim is not None else ""

    def missing(self, node: str) -> set[str]:
        """Peers that have not answered my pending claim on ``node`` (resend to them); empty otherwise."""
        claim = self._open.get(node)
        if claim is None or claim.outcome != "pending":
            return set()
        return set(claim.waiting)

    def open_claims(self) -> dict[str, Stamp]:
        """My open claims by node."""
        return {n: c.stamp for n, c in self._open.items()}

    def close_claim(self, node: str) -> None:
        """Forget my claim on ``node`` (after acting on its outcome: working on it, or backing off)."""
        self._open.pop(node, None)

    # ------------------------------------------------------------------ teammates
    def peer_left(self, agent: str) -> None:
        """``agent``'s liveliness went away: stop waiting for it and forget my answers to its claims (a restarted
        teammate counts its clock from 0 again: its new claims must not meet old answers)."""
        self._answers = {k: a for k, a in self._answers.items() if k[1].agent != agent}
        for claim in self._open.values():
            claim.waiting.discard(agent)
            if claim.outcome == "pending" and not claim.waiting:
                claim.outcome = "won"

    # ------------------------------------------------------------------ answering
    def answer(
        self,
        node: str,
        stamp: Stamp,
        *,
        done: Callable[[str], bool],
        working_on: Callable[[str], bool],
        conflicts: Callable[[str], Iterable[str]],
    ) -> Answer:
        """My answer (granted, reason) to a peer's claim ``stamp`` on ``node``; the same claim always gets the same
        answer.

        ``done(n)``: ``n`` is done in my tree; ``working_on(n)``: I work on ``n``; ``conflicts(n)``: the
        behaviors starting ``n`` excludes. The caller must already have observed ``stamp.clock``.
        """
        key = (node, stamp)
        cached = self._answers.get(key)
        if cached is None:
            cached = _Answered(*self._decide(node, stamp, done, working_on, set(conflicts(node)) - {node}))
            self._answers[key] = cached
        if cached.granted:
            self._yield_to(node, stamp, conflicts)
        return cached.granted, cached.reason

    def _decide(
        self,
        node: str,
        stamp: Stamp,
        done: Callable[[str], bool],
        working_on: Callable[[str], bool],
        rivals: set[str],
    ) -> Answer:
        if done(node):
            return False, "done"
        mine = self._open.get(node)
        if working_on(node) or (mine is not None and mine.outcome == "won"):
            return False, "working"
        for r in rivals:
            if done(r) or working_on(r):
                return False, "excluded"
        for n, claim in self._open.items():
            if (n == node or n in rivals) and claim.outcome == "won":
                return False, "excluded"
        for n, claim in self._open.items():
            if (n == node or n in rivals) and claim.outcome == "pending" and claim.stamp < stamp:
                return False, "earlier-claim"
        return True, "free"

    def _yield_to(self, node: str, stamp: Stamp, conflicts: Callable[[str], Iterable[str]]) -> None:
        """Having granted the earlier claim ``stamp``, my later pending claims it conflicts with are lost."""
        if not self._open:
            return
        rivals: set[str] | None = None
        for n, claim in self._open.items():
            if claim.outcome != "pending" or not stamp < claim.stamp:
                continue
            if n != node:
                if rivals is None:
                    rivals = set(conflicts(node))
                if n not in rivals:
                    continue
            claim.outcome = "lost"
            claim.lost_because = f"granted the earlier claim of {stamp.agent} on {node}"
