"""Unit tests of the timestamped claim rule: Lamport clocks, stamps, claims, idempotent answers."""

from __future__ import annotations

from collections.abc import Iterable

import pytest

from agents.claims import ClaimBook, LamportClock, Stamp
from agents.tree import OrNode, TaskTree, ThenNode, place

pytestmark = pytest.mark.timeout(60)


class Mate:
    """A teammate reduced to what the claim rule needs: clock, claim book and its own tree."""

    def __init__(self, name: str, tree: TaskTree) -> None:
        self.name = name
        self.clock = LamportClock()
        self.book = ClaimBook(name)
        self.tree = tree

    def claim(self, node: str, peers: Iterable[str]) -> Stamp:
        return self.book.open_claim(node, self.clock.tick(), peers)

    def answer(self, node: str, stamp: Stamp) -> tuple[bool, str]:
        self.clock.observe(stamp.clock)
        return self.book.answer(
            node,
            stamp,
            done=lambda n: self.tree.behaviors[n].done,
            working_on=lambda n: self.tree.behaviors[n].working_by == self.name,
            conflicts=self.tree.conflicting,
        )

    def hear(self, sender: Mate, node: str, stamp: Stamp) -> None:
        granted, _ = sender.answer(node, stamp)
        self.book.on_reply(sender.name, node, stamp.clock, granted)


def tree() -> TaskTree:
    return TaskTree(ThenNode("t", OrNode("fruit", place("orange"), place("apple")), place("cup"), place("tea")))


def team(*names: str) -> dict[str, Mate]:
    return {n: Mate(n, tree()) for n in names}


# ---------------------------------------------------------------------- clock and stamp
def test_lamport_clock_tick_and_observe() -> None:
    c = LamportClock()
    assert c.value == 0
    assert c.tick() == 1 and c.tick() == 2
    c.observe(10)
    assert c.value == 10
    c.observe(3)
    assert c.value == 10
    assert c.tick() == 11, "a claim made after observing 10 carries a later clock"


def test_stamp_order_is_clock_then_agent() -> None:
    assert Stamp(1, "b") < Stamp(2, "a")
    assert Stamp(3, "a") < Stamp(3, "b")
    assert sorted([Stamp(2, "a"), Stamp(1, "z"), Stamp(2, "A")]) == [Stamp(1, "z"), Stamp(2, "A"), Stamp(2, "a")]
    with pytest.raises(AttributeError):
        Stamp(1, "a").clock = 2  # type: ignore[misc]  # the test: a frozen stamp refuses assignment


# ---------------------------------------------------------------------- basic claims
def test_claim_without_peers_is_won_at_once() -> None:
    book = ClaimBook("r1")
    assert book.outcome("PLACE-cup") is None
    stamp = book.open_claim("PLACE-cup", 4, [])
    assert stamp == Stamp(4, "r1")
    assert book.outcome("PLACE-cup") == "won"
    assert book.open_claim("PLACE-tea", 5, ["r1"]) == Stamp(5, "r1")
    assert book.outcome("PLACE-tea") == "won", "I never wait for myself"


def test_claim_needs_every_peer_and_loses_on_any_denial() -> None:
    book = ClaimBook("r1")
    book.open_claim("PLACE-cup", 1, ["r2", "r3"])
    assert book.outcome("PLACE-cup") == "pending"
    assert book.missing("PLACE-cup") == {"r2", "r3"}
    book.on_reply("r2", "PLACE-cup", 1, True)
    assert book.outcome("PLACE-cup") == "pending" and book.missing("PLACE-cup") == {"r3"}
    book.on_reply("r3", "PLACE-cup", 1, True)
    assert book.outcome("PLACE-cup") == "won" and book.missing("PLACE-cup") == set()
    book.close_claim("PLACE-cup")
    assert book.outcome("PLACE-cup") is None

    book.open_claim("PLACE-tea", 2, ["r2", "r3"])
    book.on_reply("r3", "PLACE-tea", 2, False)
    assert book.outcome("PLACE-tea") == "lost"
    assert "r3" in book.lost_because("PLACE-tea")
    book.on_reply("r2", "PLACE-tea", 2, True)
    assert book.outcome("PLACE-tea") == "lost", "lost is final"


def test_duplicate_stale_and_unknown_replies_are_harmless() -> None:
    book = ClaimBook("r1")
    book.open_claim("PLACE-cup", 7, ["r2", "r3"])
    book.on_reply("r2", "PLACE-cup", 7, True)
    book.on_reply("r2", "PLACE-cup", 7, True)
    assert book.outcome("PLACE-cup") == "pending"
    book.on_reply("r3", "PLACE-cup", 3, False)
    assert book.outcome("PLACE-cup") == "pending", "a reply to an older claim is stale"
    book.on_reply("r9", "PLACE-cup", 7, False)
    assert book.outcome("PLACE-cup") == "pending", "a reply from someone never asked is ignored"
    book.on_reply("r3", "PLACE-tea", 7, False)
    assert book.outcome("PLACE-tea") is None
    book.on_reply("r3", "PLACE-cup", 7, True)
    assert book.outcome("PLACE-cup") == "won"
    book.on_reply("r3", "PLACE-cup", 7, False)
    assert book.outcome("PLACE-cup") == "won", "won is final"


def test_reopening_a_claim_makes_old_replies_stale() -> None:
    book = ClaimBook("r1")
    book.open_claim("PLACE-cup", 1, ["r2"])
    book.open_claim("PLACE-cup", 5, ["r2"])
    book.on_reply("r2", "PLACE-cup", 1, True)
    assert book.outcome("PLACE-cup") == "pending"
    book.on_reply("r2", "PLACE-cup", 5, True)
    assert book.outcome("PLACE-cup") == "won"


# ---------------------------------------------------------------------- answers
def test_answer_reasons() -> None:
    m = team("r1")["r1"]
    assert m.answer("PLACE-orange", Stamp(1, "r2")) == (True, "free")
    m.tree.set_working("PLACE-orange", "r1")
    assert m.answer("PLACE-orange", Stamp(2, "r2")) == (False, "working")
    assert m.answer("PLACE-apple", Stamp(2, "r2")) == (False, "excluded")
    m.tree.set_done("PLACE-orange", "r1")
    assert m.answer("PLACE-orange", Stamp(3, "r2")) == (False, "done")
    assert m.answer("PLACE-apple", Stamp(3, "r2")) == (False, "excluded")
    assert m.answer("PLACE-cup", Stamp(3, "r2")) == (True, "free")


def test_peer_working_in_my_tree_is_not_my_reason_to_deny() -> None:
    m = team("r1")["r1"]
    m.tree.set_working("PLACE-cup", "r3")
    assert m.answer("PLACE-cup", Stamp(1, "r2")) == (True, "free"), "r3 answers for its own work"


def test_earlier_claim_wins_later_one_is_lost() -> None:
    mates = team("r1", "r2")
    r1, r2 = mates["r1"], mates["r2"]
    s1 = r1.claim("PLACE-cup", ["r2"])
    r2.clock.observe(5)
    s2 = r2.claim("PLACE-cup", ["r1"])
    assert s1 < s2
    r2.hear(r1, "PLACE-cup", s2)
    assert r2.book.outcome("PLACE-cup") == "lost"
    r1.hear(r2, "PLACE-cup", s1)
    assert r1.book.outcome("PLACE-cup") == "won"


def test_granting_an_earlier_claim_loses_my_later_open_claim() -> None:
    r1 = team("r1")["r1"]
    r1.clock.observe(9)
    r1.claim("PLACE-cup", ["r2"])
    assert r1.answer("PLACE-cup", Stamp(4, "r2")) == (True, "free")
    assert r1.book.outcome("PLACE-cup") == "lost"
    assert "r2" in r1.book.lost_because("PLACE-cup")


def test_simultaneous_claims_exactly_one_wins_whatever_the_delivery_order() -> None:
    for first in ("r1", "r2"):
        mates = team("r1", "r2")
        r1, r2 = mates["r1"], mates["r2"]
        s1 = r1.claim("PLACE-cup", ["r2"])
        s2 = r2.claim("PLACE-cup", ["r1"])
        assert s1.clock == s2.clock == 1
        if first == "r1":
            r1.hear(r2, "PLACE-cup", s1)
            r2.hear(r1, "PLACE-cup", s2)
        else:
            r2.hear(r1, "PLACE-cup", s2)
            r1.hear(r2, "PLACE-cup", s1)
        assert r1.book.outcome("PLACE-cup") == "won", "tie on clock goes to the smaller agent id"
        assert r2.book.outcome("PLACE-cup") == "lost"


def test_three_way_simultaneous_claims() -> None:
    mates = team("a", "b", "c")
    stamps = {n: m.claim("PLACE-cup", set(mates) - {n}) for n, m in mates.items()}
    for n, m in mates.items():
        for o in mates.values():
            if o is not m:
                m.hear(o, "PLACE-cup", stamps[n])
    assert {n: m.book.outcome("PLACE-cup") for n, m in mates.items()} == {"a": "won", "b": "lost", "c": "lost"}


def test_or_alternatives_conflict() -> None:
    mates = team("r1", "r2")
    r1, r2 = mates["r1"], mates["r2"]
    s1 = r1.claim("PLACE-orange", ["r2"])
    s2 = r2.claim("PLACE-apple", ["r1"])
    r2.hear(r1, "PLACE-apple", s2)
    r1.hear(r2, "PLACE-orange", s1)
    assert r1.book.outcome("PLACE-orange") == "won"
    assert r2.book.outcome("PLACE-apple") == "lost"
    assert r1.answer("PLACE-apple", s2) == (False, "earlier-claim")
    r1.tree.set_working("PLACE-orange", "r1")
    r1.book.close_claim("PLACE-orange")
    assert r1.answer("PLACE-apple", Stamp(9, "r2")) == (False, "excluded")


def test_non_conflicting_claims_both_win() -> None:
    mates = team("r1", "r2")
    r1, r2 = mates["r1"], mates["r2"]
    s1 = r1.claim("PLACE-orange", ["r2"])
    s2 = r2.claim("PLACE-cup", ["r1"])
    r2.hear(r1, "PLACE-cup", s2)
    r1.hear(r2, "PLACE-orange", s1)
    assert r1.book.outcome("PLACE-orange") == r2.book.outcome("PLACE-cup") == "won"


def test_won_but_not_yet_working_still_denies() -> None:
    r1 = team("r1")["r1"]
    r1.claim("PLACE-orange", [])
    assert r1.book.outcome("PLACE-orange") == "won"
    assert r1.answer("PLACE-orange", Stamp(0, "a")) == (False, "working")
    assert r1.answer("PLACE-apple", Stamp(0, "a")) == (False, "excluded")
    assert r1.book.outcome("PLACE-orange") == "won"


def test_answers_are_idempotent() -> None:
    r1 = team("r1")["r1"]
    s = Stamp(1, "r2")
    assert r1.answer("PLACE-cup", s) == (True, "free")
    r1.tree.set_working("PLACE-cup", "r1")
    assert r1.answer("PLACE-cup", s) == (True, "free"), "a resent claim gets the answer it got first"
    assert r1.answer("PLACE-cup", Stamp(2, "r2")) == (False, "working"), "a new claim is answered afresh"
    r1.tree.clear_working("PLACE-cup", "r1")
    assert r1.answer("PLACE-cup", Stamp(2, "r2")) == (False, "working")


def test_resent_earlier_claim_still_preempts_a_later_claim_of_mine() -> None:
    r1 = team("r1")["r1"]
    s = Stamp(1, "r2")
    assert r1.answer("PLACE-cup", s) == (True, "free")
    assert r1.claim("PLACE-cup", ["r2"]) > s
    assert r1.answer("PLACE-cup", s) == (True, "free")
    assert r1.book.outcome("PLACE-cup") == "lost"


def test_lost_message_resend_until_answered() -> None:
    mates = team("r1", "r2", "r3")
    r1 = mates["r1"]
    s = r1.claim("PLACE-cup", ["r2", "r3"])
    r1.hear(mates["r2"], "PLACE-cup", s)
    assert r1.book.missing("PLACE-cup") == {"r3"}
    mates["r3"].answer("PLACE-cup", s)  # the reply is lost on the way
    assert r1.book.missing("PLACE-cup") == {"r3"}
    r1.hear(mates["r3"], "PLACE-cup", s)  # resent claim, same cached answer
    assert r1.book.outcome("PLACE-cup") == "won"


def test_lamport_causality_a_claim_after_an_answer_is_later() -> None:
    mates = team("r1", "r2")
    r1, r2 = mates["r1"], mates["r2"]
    r1.clock.observe(41)
    s1 = r1.claim("PLACE-cup", ["r2"])
    assert r2.answer("PLACE-cup", s1) == (True, "free")
    s2 = r2.claim("PLACE-cup", ["r1"])
    assert s2.clock > s1.clock, "r2 observed s1 before claiming"
    r2.hear(r1, "PLACE-cup", s2)
    assert r2.book.outcome("PLACE-cup") == "lost"
    r1.hear(r2, "PLACE-cup", s1)
    assert r1.book.outcome("PLACE-cup") == "won"


# ---------------------------------------------------------------------- teammates
def test_peer_left_stops_waiting() -> None:
    book = ClaimBook("r1")
    book.open_claim("PLACE-cup", 3, ["r2", "r3"])
    book.on_reply("r2", "PLACE-cup", 3, True)
    book.peer_left("r3")
    assert book.outcome("PLACE-cup") == "won"
    book.open_claim("PLACE-tea", 4, ["r3"])
    book.peer_left("r3")
    assert book.outcome("PLACE-tea") == "won"


def test_a_restarted_peer_reusing_an_old_stamp_gets_a_fresh_answer() -> None:
    """r2 claimed the cup at clock 1 (granted), died and restarted with its clock from 0: the same stamp again
    must be judged anew (r1 now works on the cup), not answered from the cache."""
    book = ClaimBook("r1")
    working: set[str] = set()

    def ask() -> tuple[bool, str]:
        return book.answer("PLACE-cup", Stamp(1, "r2"), done=lambda n: False, working_on=lambda n: n in working,
                           conflicts=lambda n: [n])

    assert ask() == (True, "free")
    book.peer_left("r2")
    working.add("PLACE-cup")
    assert ask() == (False, "working")


def test_peer_left_does_not_undo_a_loss() -> None:
    book = ClaimBook("r1")
    book.open_claim("PLACE-cup", 3, ["r2", "r3"])
    book.on_reply("r2", "PLACE-cup", 3, False)
    book.peer_left("r3")
    assert book.outcome("PLACE-cup") == "lost"
