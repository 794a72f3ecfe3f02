"""Checks a run's ``events.jsonl`` against the task's constraints.

Pure: takes the task spec and the recorded node-state changes of every teammate and returns the
violations found (THEN order, OR exclusivity, each behavior done exactly once, never two teammates working
the same behavior at once). Used by the end-to-end tests and the soak runner alike.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import pairwise

from scenarios.schema import TaskNode

INF = float("inf")


@dataclass(frozen=True)
class Interval:
    agent: str
    node: str
    start: float
    end: float
    finished: bool
    sim_start: float | None = None  # the world's clock, where the rows carry it
    sim_end: float | None = None
    detail: str = ""  # what the row that ended it said (e.g. "failed: refused ..."), if anything


@dataclass(frozen=True)
class Violation:
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"{self.kind}: {self.detail}"


def working_intervals(events: Iterable[Mapping]) -> list[Interval]:
    """Every span during which one teammate was working on one behavior, and whether it ended in done."""
    open_: dict[tuple[str, str], tuple[float, float | None]] = {}
    out: list[Interval] = []
    for e in sorted((e for e in events if "state" in e), key=lambda e: e["t"]):
        key = (e["agent"], e["node"])
        if e["state"] == "working":
            open_.setdefault(key, (e["t"], e.get("sim_time")))
        elif key in open_:
            start, sim_start = open_.pop(key)
            out.append(Interval(e["agent"], e["node"], start, e["t"], e["state"] == "done", sim_start,
                                e.get("sim_time"), str(e.get("detail", ""))))
    for (agent, node), (start, sim_start) in open_.items():
        out.append(Interval(agent, node, start, INF, False, sim_start, INF))
    return out


def _shared_s(a: Interval, b: Interval) -> float:
    """How long two spans overlap, in the world's clock when both carry it (a world that falls behind wall time
    under load stretches every wall-clock span), else in wall time."""
    if a.sim_start is not None and a.sim_end is not None and b.sim_start is not None and b.sim_end is not None:
        return min(a.sim_end, b.sim_end) - max(a.sim_start, b.sim_start)
    return min(a.end, b.end) - max(a.start, b.start)


def completions(intervals: Iterable[Interval]) -> dict[str, list[Interval]]:
    done: dict[str, list[Interval]] = defaultdict(list)
    for iv in intervals:
        if iv.finished:
            done[iv.node].append(iv)
    return done


def _behaviors(node: TaskNode) -> list[str]:
    return [n.label for _, n in node.walk() if n.type == "PLACE"]


def teammate_rows(events: Iterable[Mapping]) -> list[Mapping]:
    """Node-state rows of real teammates: not a robot's model of a person, not intent or dialog records."""
    return [e for e in events if "kind" not in e and "/" not in e["agent"]]


def _done_twice(done: Mapping[str, list[Interval]]) -> list[Violation]:
    out: list[Violation] = []
    for node, finishes in done.items():
        if len(finishes) > 1:
            who = ", ".join(f"{iv.agent}@{iv.end:.2f}" for iv in finishes)
            out.append(Violation("done-twice", f"{node} done {len(finishes)} times ({who})"))
    return out


def _by_node(intervals: Iterable[Interval]) -> dict[str, list[Interval]]:
    """behavior -> the spans worked on it, in order of start."""
    by_node: dict[str, list[Interval]] = defaultdict(list)
    for iv in intervals:
        by_node[iv.node].append(iv)
    for spans in by_node.values():
        spans.sort(key=lambda iv: iv.start)
    return by_node


def _overlaps(by_node: Mapping[str, list[Interval]], people: set[str], person_overlap_s: float) -> list[Violation]:
    """Two teammates working one behavior at once; with a person, only for longer than a dialog may take."""
    out: list[Violation] = []
    for node, spans in by_node.items():
        for a, b in pairwise(spans):
            if b.start >= a.end or a.agent == b.agent:
                continue
            if not {a.agent, b.agent} & people:
                out.append(Violation("overlap", f"{node} worked by {a.agent} and {b.agent} at once ({b.start:.2f}s)"))
            elif (both := _shared_s(a, b)) > person_overlap_s:
                out.append(Violation("overlap", f"{node} worked by {a.agent} and {b.agent} at once for {both:.2f}s from"
                                                f" {b.start:.2f}s, longer than a dialog ({person_overlap_s:.2f}s)"))
    return out


@dataclass(frozen=True)
class _Record:
    """A run's work per behavior and its completions, read against the task's structure."""

    by_node: Mapping[str, list[Interval]]
    done: Mapping[str, list[Interval]]

    def first_start(self, n: TaskNode) -> float:
        return min((iv.start for b in _behaviors(n) for iv in self.by_node.get(b, [])), default=INF)

    def done_at(self, n: TaskNode) -> float:
        if n.type == "PLACE":
            return min((iv.end for iv in self.done.get(n.label, [])), default=INF)
        times = [self.done_at(c) for c in n.children]
        if n.type == "OR":
            return min(times)
        return max(times)

    def then_order(self, n: TaskNode) -> list[Violation]:
        """Each child of a THEN started only once the one before it was done."""
        return [
            Violation("then-order", f"{nxt.label} started before {prev.label} was done (in {n.label})")
            for prev, nxt in pairwise(n.children) if self.first_start(nxt) < self.done_at(prev)
        ]

    def or_exclusive(self, n: TaskNode) -> list[Violation]:
        """At most one alternative of an OR done, and no two of them worked at once."""
        out: list[Violation] = []
        finished = [c.label for c in n.children if self.done_at(c) < INF]
        if len(finished) > 1:
            out.append(Violation("or-exclusive", f"{n.label}: alternatives {finished} all done"))
        spans = sorted(
            ((iv, c.label) for c in n.children for b in _behaviors(c) for iv in self.by_node.get(b, [])),
            key=lambda x: x[0].start,
        )
        for (a, ca), (b, cb) in pairwise(spans):
            if ca != cb and b.start < a.end:
                out.append(Violation("or-exclusive", f"{n.label}: {ca} and {cb} worked at once"))
        return out


def check(
    task: TaskNode, events: Iterable[Mapping], *, require_complete: bool = True, people: Iterable[str] = (),
    person_overlap_s: float = INF,
) -> list[Violation]:
    """All violations of the task's constraints in a run's events.

    A person and a robot on the same behavior overlap by design while the robot stops and asks; that counts
    as an overlap only when it lasts longer than ``person_overlap_s`` (the time a dialog may take, in simulated
    seconds, the clock of the person's answer delay and the dialog timeout). Every other rule holds for people too.
    """
    ivs = working_intervals(teammate_rows(events))
    done = completions(ivs)
    by_node = _by_node(ivs)
    record = _Record(by_node, done)

    out = _done_twice(done) + _overlaps(by_node, set(people), person_overlap_s)
    for _, n in task.walk():
        if n.type == "THEN":
            out += record.then_order(n)
        elif n.type == "OR":
            out += record.or_exclusive(n)
    if require_complete and record.done_at(task) == INF:
        missing = [b for b in _behaviors(task) if b not in done]
        out.append(Violation("incomplete", f"task not done; behaviors never done: {missing}"))
    return out


def allocation(events: Iterable[Mapping]) -> dict[str, str]:
    """behavior -> the teammate whose work on it ended in done."""
    rows = teammate_rows(events)
    return {node: finishes[0].agent for node, finishes in completions(working_intervals(rows)).items()}
