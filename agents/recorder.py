"""The run recorder: every teammate's node-state changes into ``events.jsonl``, and the run's ``summary.json``."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

from agents.invariants import allocation, check
from agents.timeline import draw
from bus.messages import DialogAnswer, GraspScores, HumanTruth, IntentEvent, NodeEvent, Question
from bus.session import Bus
from bus.vocabulary import NodeState, TruthState
from scenarios.schema import Scenario


class Recorder:
    """Collects NodeEvents as they arrive (times relative to the run's start) and writes them line by line;
    notes every robot's grasp score for an object at the moment a behavior on it is allocated."""

    def __init__(self, out_dir: Path, scenario: Scenario, started: float | None = None) -> None:
        self.out_dir = out_dir
        self.scenario = scenario
        self.started = started if started is not None else time.time()
        self.events: list[dict] = []
        out_dir.mkdir(parents=True, exist_ok=True)
        self._file = (out_dir / "events.jsonl").open("w", encoding="utf-8")
        self.current: dict[str, dict[str, str]] = {}
        self.left: list[str] = []
        self.sim_now = 0.0
        self._last_event: dict[tuple[str, str], tuple[float, str]] = {}
        self.robots = [t.name for t in scenario.teammates]
        self.object_of = {b.label: b.object for b in scenario.behaviors() if b.object is not None}
        self.scores: dict[str, GraspScores] = {}
        self.allocations: list[dict] = []
        self.asked: dict[str, float] = {}
        self.listeners: list[Callable[[dict], None]] = []  # each row written, as written (the dashboard)

    # idle with a node: the person stopped that behavior (the object moved away, ...)
    TRUTH_STATE: ClassVar[dict[TruthState, NodeState]] = {
        "reaching": "working", "carrying": "working", "placed": "done", "conceded": "inactive", "idle": "inactive",
    }

    def listen(self, bus: Bus) -> None:
        """Subscribe to everything a run's record holds: node events, grasp scores, people's ground truth,
        intents, dialogs, and teammates leaving (their liveliness going away)."""
        k = bus.keys
        bus.subscribe(k.events(), NodeEvent, self.on_event)
        bus.subscribe(k.grasp_scores_all(), GraspScores, self.on_grasps)
        bus.subscribe(k.truths(), HumanTruth, self.on_truth)
        bus.subscribe(k.intents(), IntentEvent, self.on_intent)
        bus.subscribe(k.questions(), Question, self.on_question)
        bus.subscribe(k.answers(), DialogAnswer, self.on_answer)
        bus.watch_alive(lambda agent, alive: None if alive else self.on_left(agent))

    def _t(self, wall_time: float) -> float:
        return round(wall_time - self.started, 4)

    def _write(self, row: dict) -> None:
        self.sim_now = max(self.sim_now, row.get("sim_time", 0.0))
        self.events.append(row)
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        for listener in self.listeners:
            listener(row)

    def on_truth(self, msg: HumanTruth, _key: str = "") -> None:
        """A person's true state (ground truth, evaluation only) as a node event of that person."""
        state = self.TRUTH_STATE.get(msg.state)
        if msg.node is None or state is None:
            return
        row = {"t": self._t(msg.wall_time), "agent": msg.human, "node": msg.node, "state": state,
               "sim_time": round(msg.sim_time, 4), "truth": msg.state}
        if state == "done":
            row["by"] = msg.human
        self.current.setdefault(msg.human, {})[msg.node] = state
        self._write(row)

    def on_intent(self, msg: IntentEvent, _key: str = "") -> None:
        self._write({"t": self._t(msg.wall_time), "kind": "intent", "agent": msg.robot, "human": msg.human,
                     "object": msg.object, "node": msg.node, "confidence": round(msg.confidence, 3),
                     "sim_time": round(msg.sim_time, 4)})

    def on_question(self, msg: Question, _key: str = "") -> None:
        self.asked.setdefault(msg.id, self._t(msg.wall_time))
        self._write({"t": self._t(msg.wall_time), "kind": "question", "id": msg.id, "agent": msg.robot,
                     "human": msg.human, "node": msg.node})

    def on_answer(self, msg: DialogAnswer, _key: str = "") -> None:
        asked = self.asked.get(msg.id)
        t = self._t(msg.wall_time)
        self._write({"t": t, "kind": "answer", "id": msg.id, "agent": msg.human, "robot": msg.robot,
                     "node": msg.node, "decision": msg.decision, "timed_out": msg.timed_out,
                     "latency_s": round(t - asked, 3) if asked is not None else None})

    def on_grasps(self, msg: GraspScores, _key: str = "") -> None:
        self.scores[msg.robot] = msg

    def _score(self, robot: str, obj: str) -> float | None:
        g = self.scores.get(robot)
        entry = g.objects.get(obj) if g is not None else None
        return round(entry.score, 1) if entry is not None else None

    def on_event(self, msg: NodeEvent, _key: str = "") -> None:
        """Record one node event; a duplicate, or one older than the last from that agent on that node (a replay),
        is not news and is dropped."""
        key = (msg.agent, msg.node)
        last = self._last_event.get(key)
        if last is not None and (msg.wall_time < last[0] or (msg.wall_time, msg.state) == last):
            return
        self._last_event[key] = (msg.wall_time, msg.state)
        row = {
            "t": self._t(msg.wall_time),
            "agent": msg.agent,
            "node": msg.node,
            "state": msg.state,
            "sim_time": round(msg.sim_time, 4),
        }
        if msg.by:
            row["by"] = msg.by
        if msg.detail:
            row["detail"] = msg.detail
        self._write(row)
        self.current.setdefault(msg.agent, {})[msg.node] = msg.state
        if msg.state == "working" and msg.node in self.object_of and "/" not in msg.agent:
            obj = self.object_of[msg.node]
            self.allocations.append(
                {"t": row["t"], "object": obj, "allocated_to": msg.agent,
                 **{r: self._score(r, obj) for r in self.robots}}
            )

    def on_left(self, agent: str, at: float | None = None) -> None:
        """``agent`` died (its liveliness went away, or the launcher killed it at wall time ``at``): whatever it was
        working on ends there and the team takes it over; ``left`` lists the teammates that left mid-behavior."""
        now = self._t(time.time() if at is None else at)
        for node, state in list(self.current.get(agent, {}).items()):
            if state == "working":
                if agent not in self.left:
                    self.left.append(agent)
                self._write({"t": now, "agent": agent, "node": node, "state": "inactive", "sim_time": self.sim_now,
                             "detail": "left: liveliness lost"})
                self.current[agent][node] = "inactive"

    def working(self) -> dict[str, str]:
        """teammate -> the behavior it works on now."""
        return {a: n for a, nodes in self.current.items() for n, s in nodes.items() if s == "working" and "/" not in a}

    def done_count(self) -> int:
        return len(allocation(self.events))

    def close(self) -> None:
        self._file.close()

    def write_scores(self) -> Path:
        """``grasp_scores.csv``: per allocation, the object, every robot's filtered score then, and who got it."""
        path = self.out_dir / "grasp_scores.csv"
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, ["t", "object", *self.robots, "allocated_to"])
            w.writeheader()
            w.writerows(self.allocations)
        return path

    def write_timeline(self, label: str = "") -> Path:
        return draw([(label, self.events)], list(self.object_of), self.out_dir / "timeline.png")

    def summary(self, scenario: Scenario, *, ended: str, wall_s: float, extra: dict | None = None) -> dict:
        """Write ``summary.json``: allocation, makespan, conflicts, success and the invariant violations."""
        violations = check(scenario.task, self.events, people=[h.name for h in scenario.humans])
        finished = [e for e in self.events if e.get("state") == "done" and e.get("by") == e["agent"]]
        done_times = [e["t"] for e in finished]
        started = [e["sim_time"] for e in self.events if e.get("state") == "working" and "/" not in e["agent"]
                   and "sim_time" in e]
        summary = {
            "scenario": scenario.name,
            "allocation": allocation(self.events),
            "makespan_s": round(max(done_times), 3) if done_times else None,
            "makespan_sim_s": round(max(e["sim_time"] for e in finished), 3) if finished else None,
            "task_sim_s": (round(max(e["sim_time"] for e in finished) - min(started), 3)
                           if finished and started else None),
            "wall_s": round(wall_s, 3),
            "conflicts": sum(1 for e in self.events if e.get("detail", "").startswith("claim-lost")),
            "success": ended == "complete" and not violations,
            "ended": ended,
            "violations": [str(v) for v in violations],
            "left": self.left,
        }
        if scenario.humans:
            summary["people"] = people_figures(self.events, [t.name for t in scenario.teammates])
        summary.update(extra or {})
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        return summary


def people_figures(events: list[dict], robots: list[str]) -> dict:
    """Intent-recognition accuracy and delay against ground truth, model reaction delay, dialogs by outcome."""
    reaches = [e for e in events if e.get("truth") == "reaching"]
    intents = [e for e in events if e.get("kind") == "intent"]
    model_active = [e for e in events if "/model:" in e["agent"] and e.get("state") in ("working", "active")]
    hits, delays, model_delays = 0, [], []
    for r in reaches:
        later = [e for e in reaches if e["agent"] == r["agent"] and e["t"] > r["t"]]
        end = min((e["t"] for e in later), default=float("inf"))
        for robot in robots:
            seen = [i for i in intents if i["agent"] == robot and i["human"] == r["agent"] and r["t"] <= i["t"] < end]
            if seen and seen[0]["node"] == r["node"]:
                hits += 1
                delays.append(seen[0]["t"] - r["t"])
            turned = [m for m in model_active if m["agent"] == f"{robot}/model:{r['agent']}" and m["node"] == r["node"]
                      and r["t"] <= m["t"] < end]
            if turned:
                model_delays.append(turned[0]["t"] - r["t"])
    first: dict[str, dict] = {}
    for e in events:
        if e.get("kind") == "answer":
            first.setdefault(e["id"], e)  # a late answer after the robot's timeout does not count again
    answers = list(first.values())
    total = len(reaches) * len(robots)
    return {
        "reaches": len(reaches),
        "intent_accuracy": round(hits / total, 3) if total else None,
        "intent_delay_s": round(sum(delays) / len(delays), 3) if delays else None,
        "model_active_delay_s": round(sum(model_delays) / len(model_delays), 3) if model_delays else None,
        "dialogs": {
            "asked": sum(1 for e in events if e.get("kind") == "question"),
            "continue": sum(1 for a in answers if a["decision"] == "continue" and not a["timed_out"]),
            "concede": sum(1 for a in answers if a["decision"] == "concede"),
            "timed_out": sum(1 for a in answers if a["timed_out"]),
        },
    }
