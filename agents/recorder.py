"""The run recorder: every teammate's node-state changes into ``events.jsonl``, and the run's ``summary.json``."""

from __future__ import annotations

import json
import time
from pathlib import Path

from agents.invariants import allocation, check
from bus.messages import NodeEvent
from scenarios.schema import Scenario


class Recorder:
    """Collects NodeEvents as they arrive (times relative to the run's start) and writes them line by line."""

    def __init__(self, out_dir: Path, started: float | None = None) -> None:
        self.out_dir = out_dir
        self.started = started if started is not None else time.time()
        self.events: list[dict] = []
        out_dir.mkdir(parents=True, exist_ok=True)
        self._file = (out_dir / "events.jsonl").open("w", encoding="utf-8")
        self.current: dict[str, dict[str, str]] = {}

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
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()

    def working(self) -> dict[str, str]:
        """teammate -> the behavior it works on now."""
        return {a: n for a, nodes in self.current.items() for n, s in nodes.items() if s == "working"}

    def done_count(self) -> int:
        return len(allocation(self.events))

    def close(self) -> None:
        self._file.close()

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
