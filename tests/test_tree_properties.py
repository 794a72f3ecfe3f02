"""Property tests: random task trees executed by one teammate, and by a team over an unreliable network.

(a) One teammate: every cycle's eligible frontier and selection match a naive reading of the rules,
    and repeatedly working on the selection completes the task within its constraints.
(b) 2-5 teammates, each the real protocol (``agents.protocol.PeerNode``) with its own TaskTree, exchange
    its Claim, ClaimReply and PeerStatus messages through a seeded in-memory network that delays,
    duplicates, reorders and loses them; the simulated shell resends pending claims when ``resend_after`` says
    (the measured round trip, backed off and jittered, in ticks) and the full status on ticks, as
    ``agents.peer`` does on the wall clock, and one teammate may crash. Checked on the ground
    truth: no two conflicting behaviors (the same one, or OR alternatives) worked on at overlapping times,
    nothing done twice, THEN order, one OR alternative, and the task completes in every live tree.
``test_broken_rules_are_caught`` runs the same simulation with parts of the claim rule broken and expects
violations, so these properties are known to be able to fail.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.claims import Answer, ClaimBook, LamportClock, Stamp
from agents.protocol import HOLD_OFF_DOUBLINGS, Inbound, Moment, Outbound, PeerNode, RoundTrip
from agents.tree import AndNode, BehaviorNode, GoalNode, OrNode, TaskTree, ThenNode, TreeNode, place
from bus.messages import Claim, ClaimReply, NodeEvent, NodeReport, PeerStatus

pytestmark = pytest.mark.timeout(60)

GOALS: dict[str, type[GoalNode]] = {"THEN": ThenNode, "AND": AndNode, "OR": OrNode}

# A tree shape: ("B", name) for a behavior, (kind, name, children) for a goal node.
Shape = tuple


@st.composite
def shapes(draw: st.DrawFn, max_depth: int = 4, max_behaviors: int = 30) -> Shape:
    budget = [draw(st.sampled_from(range(1, max_behaviors + 1)))]
    ids = itertools.count()

    def node(depth: int) -> Shape:
        if depth >= max_depth or budget[0] <= 1 or (depth > 0 and draw(st.sampled_from((False, False, False, True)))):
            budget[0] -= 1
            return ("B", f"o{next(ids)}")
        kind = draw(st.sampled_from(sorted(GOALS)))
        width = min(budget[0], draw(st.sampled_from((1, 2, 3, 4, 5))))
        children = []
        for _ in range(width):
            if budget[0] <= 0:
                break
            children.append(node(depth + 1))
        return (kind, f"{kind}{next(ids)}", children)

    return node(0)


def build(shape: Shape) -> TaskTree:
    def make(s: Shape) -> TreeNode:
        if s[0] == "B":
            return place(s[1])
        return GOALS[s[0]](s[1], *(make(c) for c in s[2]))

    return TaskTree(make(shape))


# ---------------------------------------------------------------------- a naive reading of the rules
def path(node: TreeNode) -> list[TreeNode]:
    out = [node]
    while out[-1].parent is not None:
        out.append(out[-1].parent)
    return out[::-1]


def under(node: TreeNode) -> list[BehaviorNode]:
    if isinstance(node, BehaviorNode):
        return [node]
    assert isinstance(node, GoalNode)
    return [b for c in node.children for b in under(c)]


def ref_done(node: TreeNode, done: Callable[[BehaviorNode], bool]) -> bool:
    if isinstance(node, BehaviorNode):
        return done(node)
    assert isinstance(node, GoalNode)
    results = [ref_done(c, done) for c in node.children]
    return any(results) if isinstance(node, OrNode) else all(results)


def ref_eligible(tree: TaskTree, lowered: Iterable[str]) -> list[str]:
    lowered = set(lowered)
    started = lambda n: any(b.done or b.working_by is not None for b in under(n))  # noqa: E731
    out = []
    for name, b in tree.behaviors.items():
        if b.done or b.working_by is not None:
            continue
        chain = path(b)
        if any(n.name in lowered for n in chain):
            continue
        ok = True
        for parent, child in itertools.pairwise(chain):
            assert isinstance(parent, GoalNode)
            i = parent.children.index(child)
            if isinstance(parent, ThenNode) and not all(ref_done(c, lambda x: x.done) for c in parent.children[:i]):
                ok = False
            if isinstance(parent, OrNode) and any(started(c) for c in parent.children if c is not child):
                ok = False
        if ok:
            out.append(name)
    return out


# ---------------------------------------------------------------------- checks on what really happened
@dataclass
class Work:
    agent: str
    node: str
    start: float
    end: float = math.inf
    done: bool = False


def violations(tree: TaskTree, work: list[Work]) -> list[str]:
    """Everything wrong with an execution, judged on the ground truth of who worked when."""
    return Judgement(tree, work).found


class Judgement:
    """The checks of ``violations``: overlaps, doubles, THEN order and OR choice, on who worked when."""

    def __init__(self, tree: TaskTree, work: list[Work]) -> None:
        self.found: list[str] = []
        self.done_at: dict[str, float] = {}
        self.starts: dict[str, float] = {}
        for w in work:
            self.starts[w.node] = min(self.starts.get(w.node, math.inf), w.start)
            if w.done:
                if w.node in self.done_at:
                    self.found.append(f"{w.node} done twice")
                self.done_at[w.node] = min(self.done_at.get(w.node, math.inf), w.end)
        self.overlaps(tree, work)
        self.check(tree.root, True)

    def overlaps(self, tree: TaskTree, work: list[Work]) -> None:
        for i, a in enumerate(work):
            for b in work[i + 1 :]:
                if a.start < b.end and b.start < a.end and tree.conflicts(a.node, b.node):
                    self.found.append(f"{a.agent} on {a.node} [{a.start},{a.end}) overlaps "
                                      f"{b.agent} on {b.node} [{b.start},{b.end})")
        for w in work:
            for other in tree.conflicting(w.node):
                if self.done_at.get(other, math.inf) <= w.start:
                    self.found.append(f"{w.agent} started {w.node} at {w.start} after its alternative {other} was done")

    def done_time(self, n: TreeNode) -> float:
        if isinstance(n, BehaviorNode):
            return self.done_at.get(n.name, math.inf)
        assert isinstance(n, GoalNode)
        times = [self.done_time(c) for c in n.children]
        return min(times) if isinstance(n, OrNode) else max(times)

    def check(self, n: TreeNode, required: bool) -> None:
        if isinstance(n, BehaviorNode):
            if required and n.name not in self.done_at:
                self.found.append(f"{n.name} required but never done")
            if not required and n.name in self.done_at:
                self.found.append(f"{n.name} done but its OR alternative was not chosen")
            return
        assert isinstance(n, GoalNode)
        if isinstance(n, ThenNode):
            self.then_order(n)
        if isinstance(n, OrNode):
            chosen = [c for c in n.children if any(b.name in self.done_at for b in under(c))]
            if len(chosen) > 1:
                self.found.append(f"OR {n.name}: alternatives {[c.name for c in chosen]} all have done work")
            if required and not chosen:
                self.found.append(f"OR {n.name} required but no alternative done")
            for c in n.children:
                self.check(c, required and bool(chosen) and c is chosen[0])
        else:
            for c in n.children:
                self.check(c, required)

    def then_order(self, n: ThenNode) -> None:
        for j, child in enumerate(n.children):
            first = min((self.starts.get(b.name, math.inf) for b in under(child)), default=math.inf)
            for earlier in n.children[:j]:
                if self.done_time(earlier) > first:
                    self.found.append(f"THEN {n.name}: {child.name} started at {first} before {earlier.name} was done")


# ---------------------------------------------------------------------- (a) one teammate
@given(shape=shapes(), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_single_teammate_follows_the_rules_and_completes(shape: Shape, seed: int) -> None:
    rng = random.Random(seed)
    tree = build(shape)
    names = list(tree.behaviors)
    potentials = {n: rng.choice([0.5, 1.0, 2.0, rng.uniform(0.01, 10.0)]) for n in names}
    lowered: dict[str, int] = {}
    work: list[Work] = []
    for cycle in range(20 * len(names) + 200):
        if tree.complete:
            break
        expected = ref_eligible(tree, lowered)
        assert tree.eligible() == expected
        assert [n for n in names if tree.is_eligible(n)] == expected
        for name, node in tree.nodes.items():
            assert node.done == ref_done(node, lambda b: b.done), name
        chosen = tree.update(potentials)
        best = max(expected, key=lambda n: (potentials[n], -names.index(n)), default=None)
        assert chosen == best
        assert [n for n, b in tree.behaviors.items() if b.active] == ([chosen] if chosen else [])
        assert tree.root.activation_potential == (potentials[best] if best else 0.0)
        lowered = {n: c - 1 for n, c in lowered.items() if c > 1}
        if chosen is None:
            continue
        roll = rng.random()
        if roll < 0.1:
            k = rng.randint(1, 5)
            tree.lower_activation(chosen, k)
            lowered[chosen] = k
            continue
        tree.set_working(chosen, "r1")
        w = Work("r1", chosen, cycle)
        work.append(w)
        assert not tree.is_eligible(chosen)
        if roll < 0.2:
            tree.clear_working(chosen, "r1")
            w.end = cycle + 0.5
        else:
            tree.set_done(chosen, "r1")
            w.end, w.done = cycle + 0.5, True
    assert tree.complete
    assert violations(tree, work) == []
    assert tree.update(potentials) is None


# ---------------------------------------------------------------------- (b) a team over an unreliable network
@dataclass(frozen=True)
class Net:
    """How unreliable the in-memory network is."""

    max_delay: int = 3
    loss: float = 0.0
    duplicate: float = 0.0


@dataclass(order=True)
class _Parcel:
    at: int
    seq: int
    to: str = field(compare=False)
    msg: Inbound = field(compare=False)


class Network:
    """Carries the real protocol's messages as the bus would, after 1..max_delay ticks, maybe never, maybe twice, in
    any order: a Claim or a PeerStatus to every other teammate, a ClaimReply to its ``to``, a NodeEvent to no one
    (it is the recorder's). The crashing teammate's statuses always arrive: what it did before it crashed is
    then known to the rest, as the claim rule assumes of a teammate that left."""

    def __init__(self, rng: random.Random, net: Net, team: list[str], reliable_status_from: str | None) -> None:
        self.rng, self.net, self.team = rng, net, team
        self.queue: list[_Parcel] = []
        self.seq = itertools.count()
        self.reliable_status_from = reliable_status_from

    def send(self, now: int, sender: str, outbound: list[Outbound]) -> None:
        for msg in outbound:
            if isinstance(msg, NodeEvent):
                continue
            to = [msg.to] if isinstance(msg, ClaimReply) else [p for p in self.team if p != sender]
            reliable = isinstance(msg, PeerStatus) and sender == self.reliable_status_from
            for p in to:
                if not reliable and self.rng.random() < self.net.loss:
                    continue
                for _ in range(2 if self.rng.random() < self.net.duplicate else 1):
                    at = now + self.rng.randint(1, self.net.max_delay)
                    heapq.heappush(self.queue, _Parcel(at, next(self.seq), p, msg))

    def due(self, now: int) -> list[_Parcel]:
        out = []
        while self.queue and self.queue[0].at <= now:
            out.append(heapq.heappop(self.queue))
        self.rng.shuffle(out)
        return out


@dataclass(frozen=True)
class Rules:
    """Which parts of the claim rule are in force; the real rule has all of them."""

    answer: bool = True
    observe: bool = True
    yield_to_earlier: bool = True
    or_conflicts: bool = True


class AlwaysGrant(ClaimBook):
    """A broken claim rule: grants every claim."""

    def answer(self, node: str, stamp: Stamp, *, done: Callable[[str], bool], working_on: Callable[[str], bool],
               conflicts: Callable[[str], Iterable[str]]) -> Answer:
        return True, "free"


class NeverYields(ClaimBook):
    """A broken claim rule: granting an earlier claim does not lose my later one."""

    def _yield_to(self, node: str, stamp: Stamp, conflicts: Callable[[str], Iterable[str]]) -> None:
        return None


class BlindToOr(ClaimBook):
    """A broken claim rule: OR alternatives do not conflict, only the same behavior does."""

    def answer(self, node: str, stamp: Stamp, *, done: Callable[[str], bool], working_on: Callable[[str], bool],
               conflicts: Callable[[str], Iterable[str]]) -> Answer:
        return super().answer(node, stamp, done=done, working_on=working_on, conflicts=lambda n: [n])


class Unobservant(LamportClock):
    """A broken Lamport clock: received clocks are not taken in."""

    __slots__ = ()

    def observe(self, other: int) -> None:
        return None


def breaking(peer: PeerNode, rules: Rules) -> PeerNode:
    """``peer`` with the parts of its claim rule that ``rules`` leaves out broken (none, for the real rule)."""
    book: type[ClaimBook] = ClaimBook
    if not rules.answer:
        book = AlwaysGrant
    elif not rules.yield_to_earlier:
        book = NeverYields
    elif not rules.or_conflicts:
        book = BlindToOr
    if book is not ClaimBook:
        peer.claims = book(peer.me)
    if not rules.observe:
        peer.clock = Unobservant()
    return peer


class Teammate:
    """One simulated robot process around the real ``PeerNode``, doing on ticks what ``RobotTeammate.run`` and
    ``PeerProtocol`` do in wall time: the update loop, a claim resent after ``resend_after`` ticks (at least
    RESEND) while it is pending and settled once it is not, ``hold_off`` ticks of waiting after a lost one, work
    of a random length that sometimes fails, a full status every FULL_STATUS ticks."""

    RESEND = 4
    RESEND_CEILING = 32
    FULL_STATUS = 15

    def __init__(self, name: str, shape: Shape, team: list[str], potentials: dict[str, float], rules: Rules,
                 rng: random.Random, net: Network, work: list[Work], max_work: int, fail: float,
                 intents: bool = True) -> None:
        self.name = name
        self.tree = build(shape)
        self.peer = breaking(PeerNode(
            name, self.tree, set(team), lower_cycles=rng.randint(1, 8),
            resend_floor=self.RESEND, resend_ceiling=self.RESEND_CEILING, rng=random.Random(rng.random()),
            intents=intents and rng.random() < 0.7,
        ), rules)
        for mate in team:
            self.peer.on_alive(mate, True)
        self.potentials = potentials
        self.rng, self.net, self.work = rng, net, work
        self.max_work, self.fail = max_work, fail
        self.mode = "idle"
        self.node = ""
        self.resend_at = 0
        self.until = 0
        self.current: Work | None = None
        self.alive = True

    def flush(self, now: int) -> None:
        self.net.send(now, self.name, self.peer.take_outbound())

    def receive(self, now: int, msg: Inbound) -> None:
        self.peer.receive(msg, float(now))
        self.flush(now)

    def peer_left(self, now: int, agent: str) -> None:
        self.peer.on_alive(agent, False)
        self.flush(now)

    def step(self, now: int) -> None:
        at = Moment(float(now), float(now))
        if now % self.FULL_STATUS == 0:
            self.peer.full_status()
        if self.mode == "working":
            self._work(now, at)
        elif self.mode == "claiming":
            self._claim(now, at)
        elif now >= self.until and not self.tree.complete:
            choice = self.tree.update(self.potentials)
            self.peer.emit_changes(at)
            if choice is not None:
                self.peer.open_claim(choice, at)
                self.mode, self.node = "claiming", choice
                self.resend_at = now + math.ceil(self.peer.resend_after(choice))
        self.flush(now)

    def _claim(self, now: int, at: Moment) -> None:
        if self.peer.outcome(self.node) == "pending":
            if now >= self.resend_at:
                self.peer.resend_claim(self.node)
                self.resend_at = now + math.ceil(self.peer.resend_after(self.node))
            return
        if self.peer.settle_claim(self.node, at):
            self.current = Work(self.name, self.node, now)
            self.work.append(self.current)
            self.mode, self.until = "working", now + self.rng.randint(1, self.max_work)
        else:
            self.mode, self.until = "idle", now + math.ceil(self.peer.hold_off())

    def _work(self, now: int, at: Moment) -> None:
        if now < self.until:
            return
        assert self.current is not None
        self.current.end = now
        placed = self.rng.random() >= self.fail
        self.current.done = placed
        self.peer.finish(self.node, placed, at, lower_cycles=self.rng.randint(1, 6))
        self.mode, self.current = "idle", None


@dataclass
class Outcome:
    violations: list[str]
    ticks: int
    work: list[Work]


def simulate(shape: Shape, n: int, seed: int, net: Net, *, rules: Rules = Rules(), max_work: int = 8,
             fail: float = 0.1, crash: bool = False, max_ticks: int = 6000, intents: bool = True) -> Outcome:
    """``intents``: most teammates hold behaviors they granted claims on out of their choice while the claim is
    unresolved; False turns that off, leaving more races for a broken rule to lose."""
    rng = random.Random(seed)
    names = [f"r{i}" for i in range(n)]
    probe = build(shape)
    crasher = rng.choice(names) if crash and n > 1 else None
    network = Network(rng, net, names, crasher)
    work: list[Work] = []
    team = {
        name: Teammate(name, shape, names, {b: rng.uniform(0.1, 10.0) for b in probe.behaviors}, rules, rng, network,
                       work, max_work, fail, intents)
        for name in names
    }
    crash_at = rng.randint(1, 8 * len(probe.behaviors) + 10) if crasher else -1
    detect_at = crash_at + net.max_delay + 1
    now = 0
    for now in range(1, max_ticks + 1):
        if now == crash_at and crasher is not None:
            dead = team[crasher]
            dead.alive = False
            if dead.current is not None:
                dead.current.end = now
        if now == detect_at and crasher is not None:
            for m in team.values():
                if m.alive:
                    m.peer_left(now, crasher)
        for parcel in network.due(now):
            if team[parcel.to].alive:
                team[parcel.to].receive(now, parcel.msg)
        order = [m for m in team.values() if m.alive]
        rng.shuffle(order)
        for m in order:
            m.step(now)
        if all(m.tree.complete and m.mode == "idle" for m in team.values() if m.alive) and now > detect_at:
            break
    found = violations(probe, work)
    for m in team.values():
        if m.alive and not m.tree.complete:
            found.append(f"{m.name}'s tree never completed (eligible {m.tree.eligible()}, mode {m.mode})")
    return Outcome(found, now, work)


nets = st.builds(
    Net,
    max_delay=st.integers(1, 6),
    loss=st.sampled_from([0.0, 0.05, 0.2, 0.4]),
    duplicate=st.sampled_from([0.0, 0.1, 0.3]),
)


@given(shape=shapes(), n=st.integers(2, 5), seed=st.integers(0, 2**32 - 1), net=nets,
       max_work=st.integers(1, 15), crash=st.booleans())
@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_team_never_overlaps_and_completes(shape: Shape, n: int, seed: int, net: Net, max_work: int,
                                           crash: bool) -> None:
    result = simulate(shape, n, seed, net, max_work=max_work, crash=crash)
    assert result.violations == [], result.violations[:5]


# ---------------------------------------------------------------------- the properties can fail
CONTESTED: Shape = (
    "AND", "root",
    [
        ("THEN", "seq", [("B", "a"), ("B", "b"), ("B", "c")]),
        ("OR", "alts", [("B", "x"), ("THEN", "alt2", [("B", "y"), ("B", "z")]), ("B", "w")]),
        ("B", "d"),
    ],
)


@pytest.mark.parametrize(
    "rules",
    [Rules(answer=False), Rules(observe=False, yield_to_earlier=False), Rules(or_conflicts=False)],
    ids=["always-grant", "no-lamport-observe-nor-yield", "no-or-conflicts"],
)
def test_broken_rules_are_caught(rules: Rules) -> None:
    caught = 0
    for seed in range(60):
        net = Net(max_delay=1 + seed % 5, loss=0.1 * (seed % 3), duplicate=0.2)
        result = simulate(CONTESTED, 2 + seed % 4, seed, net, rules=rules, max_work=10, intents=False)
        caught += bool(result.violations)
    assert caught > 0, f"the simulation found nothing wrong with {rules}"


@pytest.mark.parametrize("intents", [True, False], ids=["intents", "no-intents"])
def test_real_rule_on_the_contested_tree(intents: bool) -> None:
    for seed in range(60):
        net = Net(max_delay=1 + seed % 5, loss=0.1 * (seed % 3), duplicate=0.2)
        result = simulate(CONTESTED, 2 + seed % 4, seed, net, max_work=10, intents=intents)
        assert result.violations == [], (seed, result.violations[:5])


# ---------------------------------------------------------------------- pacing
def _pair() -> tuple[PeerNode, TaskTree]:
    """r0's PeerNode on a tree with a plain behavior and an OR of two, r1 alive beside it."""
    tree = TaskTree(AndNode("root", place("a"), OrNode("alts", place("x"), place("y"))))
    peer = PeerNode("r0", tree, {"r0", "r1"}, lower_cycles=5, rng=random.Random(0))
    peer.on_alive("r1", True)
    return peer, tree


def test_resend_follows_the_round_trip_and_backs_off() -> None:
    peer, tree = _pair()
    peer.round_trip = RoundTrip(floor=0.2, ceiling=2.0)
    peer.rng = random.Random(1)
    peer.open_claim("PLACE-a", Moment(100.0, 0.0))
    assert 0.2 <= peer.resend_after("PLACE-a") <= 0.25
    peer.resend_claim("PLACE-a")
    assert 0.4 <= peer.resend_after("PLACE-a") <= 0.5
    peer.receive(ClaimReply(agent="r1", to="r0", node="PLACE-a", clock=5, claim_clock=1, granted=True,
                            reason="free"), 103.0)
    assert peer.round_trip.srtt is None, "a resent claim's reply is no sample (Karn)"
    peer.settle_claim("PLACE-a", Moment(103.0, 0.0))
    peer.finish("PLACE-a", True, Moment(103.0, 0.0))
    peer.open_claim("PLACE-x", Moment(200.0, 0.0))
    peer.receive(ClaimReply(agent="r1", to="r0", node="PLACE-x", clock=9, claim_clock=peer.claims.open_claims()[
        "PLACE-x"].clock, granted=True, reason="free"), 200.5)
    assert peer.round_trip.srtt == 0.5
    assert 1.5 <= peer.round_trip.timeout() <= 1.5 + 1e-9
    assert peer.hold_off() == 0.0, "no claim lost yet"
    spans = []
    for lost in range(1, 6):
        peer.open_claim("PLACE-y", Moment(300.0, 0.0))
        stamp = peer.claims.open_claims()["PLACE-y"]
        peer.receive(ClaimReply(agent="r1", to="r0", node="PLACE-y", clock=20 + lost, claim_clock=stamp.clock,
                                granted=False, reason="working"), 300.1)
        assert not peer.settle_claim("PLACE-y", Moment(300.1, 0.0))
        holds = [peer.hold_off() for _ in range(200)]
        assert len(set(holds)) > 1, "a random share of the round trip"
        spans.append(max(holds))
    assert all(0.0 < m <= 0.5 * 2 ** min(k, HOLD_OFF_DOUBLINGS) for k, m in enumerate(spans))
    assert spans[0] <= 0.5 < spans[1] <= 1.0 < spans[2], "doubled for each claim lost in a row"
    assert spans[-1] <= peer.round_trip.ceiling
    assert peer.settle_claim("PLACE-x", Moment(301.0, 0.0)) and peer.hold_off() == 0.0, "a win starts the count again"
    for _ in range(5):
        peer.round_trip.sample(10.0)
    assert peer.round_trip.timeout() == 2.0


def test_no_hold_off_before_a_round_trip_is_measured() -> None:
    peer, _ = _pair()
    assert peer.hold_off() == 0.0


# ---------------------------------------------------------------------- what goes to the team
def _statuses(peer: PeerNode) -> list[PeerStatus]:
    return [m for m in peer.take_outbound() if isinstance(m, PeerStatus)]


def test_a_status_delta_carries_news_not_echoes() -> None:
    peer, tree = _pair()
    at = Moment(1.0, 0.0)
    peer.emit_changes(at)
    assert len(_statuses(peer)) == 1, "a teammate came alive: the whole tree goes out"
    peer.receive(PeerStatus(agent="r1", clock=3, full=False, nodes=[], done_by={"PLACE-a": "r1"}))
    peer.emit_changes(at)
    out = peer.take_outbound()
    assert [m.node for m in out if isinstance(m, NodeEvent)] == ["PLACE-a"], "the recorder hears what I learned"
    assert not [m for m in out if isinstance(m, PeerStatus)], "r1's news is not echoed back to the team"
    tree.set_working("PLACE-x", "r0")
    peer.emit_changes(at)
    (delta,) = _statuses(peer)
    assert {r.node for r in delta.nodes} == {"PLACE-a", "PLACE-x"}, "my news, with what waited for it"
    tree.clear_working("PLACE-x", "r0")
    peer.emit_changes(at)
    assert len(_statuses(peer)) == 1, "stopping work is news too"
    peer.full_status()
    peer.take_outbound()
    tree.set_done("PLACE-x", "r0")
    peer.emit_changes(at)
    assert len(_statuses(peer)) == 1, "so is finishing"


def test_a_leaving_teammate_owes_its_last_status_only_to_peers_that_know_less() -> None:
    tree = TaskTree(AndNode("root", place("a"), place("b")))
    peer = PeerNode("r0", tree, {"r0", "r1", "r2"})
    for mate in ("r1", "r2"):
        peer.on_alive(mate, True)
    tree.set_done("PLACE-a", "r0")
    tree.set_done("PLACE-b", "r0")
    assert not peer.peers_caught_up(), "nobody has said anything yet"
    peer.receive(PeerStatus(agent="r1", clock=3, full=True, nodes=[], done_by={"PLACE-a": "r0", "PLACE-b": "r0"}))
    peer.receive(PeerStatus(agent="r2", clock=4, full=True, nodes=[], done_by={"PLACE-a": "r0"}))
    assert not peer.peers_caught_up(), "r2 does not know PLACE-b is done"
    peer.receive(PeerStatus(agent="r2", clock=2, full=True, nodes=[], done_by={"PLACE-a": "r0", "PLACE-b": "r0"}))
    assert not peer.peers_caught_up(), "an older status of r2's arriving late says nothing of what it knows now"
    peer.receive(PeerStatus(agent="r2", clock=6, full=False, nodes=[], done_by={"PLACE-a": "r0", "PLACE-b": "r0"}))
    assert peer.peers_caught_up()
    peer.on_alive("r3", True)
    assert peer.peers_caught_up(), "r3 is no teammate of this team's"
    peer.on_alive("r2", False)
    assert peer.peers_caught_up()


def test_a_granted_claim_holds_its_behavior_until_resolved() -> None:
    peer, tree = _pair()
    potentials = {"PLACE-a": 1.0, "PLACE-x": 5.0, "PLACE-y": 2.0}
    assert tree.update(potentials) == "PLACE-x"
    peer.receive(Claim(agent="r1", node="PLACE-x", clock=1))
    (reply,) = [m for m in peer.take_outbound() if isinstance(m, ClaimReply)]
    assert reply.granted
    assert [tree.update(potentials) for _ in range(30)] == ["PLACE-y"] * 30, "held while r1's claim is open"
    active = NodeReport(node="PLACE-x", state="active")
    peer.receive(PeerStatus(agent="r1", clock=3, full=True, nodes=[active]))
    assert tree.update(potentials) == "PLACE-y", "r1 still claims it"
    peer.receive(PeerStatus(agent="r1", clock=4, full=True, nodes=[NodeReport(node="PLACE-x", state="inactive")]))
    assert tree.update(potentials) == "PLACE-x", "r1 lost it: free to choose again"
    peer.receive(Claim(agent="r1", node="PLACE-y", clock=9))
    peer.receive(Claim(agent="r1", node="PLACE-a", clock=12))
    assert tree.held() == ["PLACE-a"], "a new claim of r1's replaces its last"
    peer.on_alive("r1", False)
    assert tree.held() == [], "r1 gone: nothing held for it"


def test_a_resend_asks_only_the_peers_still_missing() -> None:
    tree = TaskTree(AndNode("root", place("a"), OrNode("alts", place("x"), place("y"))))
    peer = PeerNode("r0", tree, {"r0", "r1", "r2"}, rng=random.Random(0))
    for mate in ("r1", "r2"):
        peer.on_alive(mate, True)
    peer.open_claim("PLACE-a", Moment(1.0, 0.0))
    (first,) = [m for m in peer.take_outbound() if isinstance(m, Claim)]
    assert first.ask == [], "the first send asks everyone"
    peer.receive(ClaimReply(agent="r1", to="r0", node="PLACE-a", clock=5, claim_clock=first.clock, granted=True,
                            reason="free"), 1.1)
    peer.resend_claim("PLACE-a")
    (again,) = [m for m in peer.take_outbound() if isinstance(m, Claim)]
    assert (again.clock, again.ask) == (first.clock, ["r2"])
    r1 = PeerNode("r1", TaskTree(AndNode("root", place("a"), OrNode("alts", place("x"), place("y")))),
                  {"r0", "r1", "r2"})
    assert r1.receive(first) and r1.take_outbound(), "asked: r1 answers"
    assert not r1.receive(again) and not r1.take_outbound(), "r1's answer is in: the resend passes it by"


def test_the_heartbeat_slows_as_the_team_grows() -> None:
    names = {f"r{i}" for i in range(32)}
    peer = PeerNode("r0", TaskTree(AndNode("root", place("a"))), names)
    for mate in sorted(names - {"r0"})[:7]:
        peer.on_alive(mate, True)
    assert peer.full_status_period(0.5) == 0.5, "eight teammates: the base period"
    for mate in names - {"r0"}:
        peer.on_alive(mate, True)
    assert peer.full_status_period(0.5) == 2.0, "32: four times as long, so each receives as many statuses"
