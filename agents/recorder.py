"""The run recorder: every teammate's node-state changes into ``events.jsonl``, and the run's ``summary.json``."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

from agents.invariants import allocation, check
from agents.timeline import draw
from bus.messages import GraspScores, NodeEvent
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
        self.robots = [t.name for t in scenario.teammates]
        self.object_of = {b.label: b.object for b in scenario.behaviors()}
        self.scores: dict[str, GraspScores] = {}
        self.allocations: list[dict] = []

    def on_grasps(self, msg: GraspScores, _key: str = "") -> None:
        self.scores[msg.robot] = msg

    def _score(self, robot: str, obj: str) -> float | None:
        g = self.scores.get(robot)
        entry = g.objects.get(obj) if g is not None else None
        return round(entry.score, 1) if entry is not None else None

    def on_event(self, msg: NodeEvent, _key: str = "") -> None:
        row = {
            "t": round(msg.wall_time - self.started, 4),
            "agent": msg.agent,
            "node": msg.node,
            "state": msg.state,
            "sim_time": round(msg.sim_time, 4),
        }
        if msg.by:
            row["by"] = msg.by
        if msg.detail:
            row["detail"] = msg.detail
        self.events.append(row)
        self.current.setdefault(msg.agent, {})[msg.node] = msg.state
        if msg.state == "working" and msg.node in self.object_of:
            obj = self.object_of[msg.node]
            self.allocations.append(
                {"t": row["t"], "object": obj, "allocated_to": msg.agent, **{r: self._score(r, obj) for r in self.robots}}
            )
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()

    def working(self) -> dict[str, str]:
        """teammate -> the behavior it works on now."""
        return {a: n for a, nodes in self.current.items() for n, s in nodes.items() if s == "working"}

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
        violations = check(scenario.task, self.events)
        finished = [e for e in self.events if e["state"] == "done" and e.get("by") == e["agent"]]
        done_times = [e["t"] for e in finished]
        summary = {
            "scenario": scenario.name,
            "allocation": allocation(self.events),
            "makespan_s": round(max(done_times), 3) if done_times else None,
            "makespan_sim_s": round(max(e["sim_time"] for e in finished), 3) if finished else None,
            "wall_s": round(wall_s, 3),
            "conflicts": sum(1 for e in self.events if e.get("detail", "").startswith("claim-lost")),
            "success": ended == "complete" and not violations,
            "ended": ended,
            "violations": [str(v) for v in violations],
        }
        summary.update(extra or {})
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        return summary
