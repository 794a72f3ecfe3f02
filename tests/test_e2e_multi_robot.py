"""End to end: `hrteam run` on the multi-robot task with a real world server and two robot processes."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from conftest import processes_with

from agents.invariants import check, working_intervals
from scenarios.schema import SHIPPED, load_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.timeout(300)
def test_multi_robot_task_completes_with_both_robots(tmp_path: Path) -> None:
    team = "e2e" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "run", "multi-robot-1", "--speed", "10", "--out", str(out),
         "--team", team, "--timeout", "240"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(out.glob("*.log")))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:] + logs
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    task = load_scenario(SHIPPED / "multi-robot-1.yaml").task

    assert summary["success"] is True
    assert check(task, events) == []
    behaviors = {n.label for _, n in task.walk() if n.type == "PLACE"}
    done = summary["allocation"]
    assert len(done) == len(behaviors) - 1  # one fruit, not both
    assert ("PLACE-orange" in done) != ("PLACE-apple" in done)
    assert set(done.values()) == {"pr2", "baxter"}, done
    for row in events:
        assert set(row) >= {"t", "agent", "node", "state"} and row["state"] in ("inactive", "active", "working", "done")
    for agent in ("pr2", "baxter"):
        final = {e["node"]: e["state"] for e in events if e["agent"] == agent}
        assert all(final.get(b) == "done" for b in done), (agent, final)
    assert all(iv.end != float("inf") for iv in working_intervals(events)), "a teammate was still working at the end"
    assert summary["makespan_s"] > 0 and isinstance(summary["conflicts"], int)
    assert "done 6/6" in r.stdout
    assert processes_with(team) == [], "child processes outlived the run"
