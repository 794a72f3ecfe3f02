"""Outcomes do not depend on machine load: paper-1 by distance and grasp score, run at ``--speed 10`` beside two
CPU hogs (as many as the machine has cores here), allocates every behavior as the README's table says, because the
world slows simulated time instead of letting the robots decide on stale grasp scores (``world.pacing``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.invariants import check
from scenarios.schema import load_scenario, resolve
from tests.conftest import Procs

ROOT = Path(__file__).resolve().parent.parent
# README, "Who placed what": paper-1 with the grasp score, the paper's allocation (tea set to pr2, food to baxter)
PAPER_1 = {"PLACE-cup": "pr2", "PLACE-sugar": "pr2", "PLACE-teapot": "pr2", "PLACE-sandwich": "baxter",
           "PLACE-apple": "baxter", "PLACE-burger": "baxter"}
HOGS = 2


@pytest.mark.timeout(420)
def test_paper_1_allocates_as_on_a_quiet_machine_beside_cpu_hogs(procs: Procs, tmp_path: Path) -> None:
    for _ in range(HOGS):
        procs.python("-c", "while True: pass", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = tmp_path / "run"
    run = subprocess.run(
        [sys.executable, "-m", "cli", "run", "--no-record", "paper-1", "--metric", "distance-and-grasp", "--speed",
         "10",
         "--seed", "1", "--out", str(out), "--quiet", "--timeout", "360"],
        cwd=ROOT, capture_output=True, text=True, timeout=400, check=False,
    )
    summary = json.loads((out / "summary.json").read_text())
    assert run.returncode == 0 and summary["success"], (run.stdout[-2000:], run.stderr[-2000:])
    assert summary["allocation"] == PAPER_1
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines() if line.strip()]
    assert check(load_scenario(resolve("paper-1")).task, events) == []
    waits = [line for line in (out / "world.log").read_text().splitlines() if "waits at" in line]
    assert waits, "the world never waited for grasp scores beside the hogs: the test did not load the machine"
