"""End to end under injected faults: latency, jitter, loss, duplication and reordering on all teammate traffic."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from agents.invariants import check
from conftest import processes_with
from scenarios.schema import SHIPPED, load_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.timeout(300)
def test_multi_robot_task_survives_a_slow_lossy_network(tmp_path: Path) -> None:
    team = "faults" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "run", "multi-robot-1", "--speed", "10", "--out", str(out), "--team", team,
         "--timeout", "240", "--seed", "1", "--latency", "30", "--jitter", "20", "--loss", "0.1", "--dup", "0.1",
         "--reorder", "0.1"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    assert r.returncode in (0, 1) and "hrteam: " in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    summary = json.loads((out / "summary.json").read_text())
    # The protocol must hold under faults; the physics may still end a run early (a tipped object), cleanly.
    assert summary["ended"] == "complete" or "task cannot complete" in summary["ended"], summary["ended"]
    assert check(load_scenario(SHIPPED / "multi-robot-1.yaml").task, events, require_complete=False) == []
    assert summary["allocation"], "nothing was placed"
    assert processes_with(team) == []


def test_fault_options_are_checked() -> None:
    r = subprocess.run([sys.executable, "-m", "cli", "run", "--loss", "1.5"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--loss" in r.stderr and "Traceback" not in r.stderr
