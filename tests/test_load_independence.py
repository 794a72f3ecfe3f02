"""Outcomes do not depend on machine load: paper-1 by distance and grasp score, run at ``--speed 10`` beside two
CPU hogs (as many as the machine has cores here), allocates every behavior as the README's table says, because the
world slows simulated time instead of letting the robots decide on stale grasp scores (``world.pacing``): every
claim is made on scores at most the staleness bound old."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from agents.invariants import check
from scenarios.schema import load_scenario, resolve
from tests.conftest import Procs
from world.pacing import SCORE_STALE_SIM_S
from world.server import MAX_STATE_HZ

ROOT = Path(__file__).resolve().parent.parent
# README, "Who placed what": paper-1 with the grasp score, the paper's allocation (tea set to pr2, food to baxter)
PAPER_1 = {"PLACE-cup": "pr2", "PLACE-sugar": "pr2", "PLACE-teapot": "pr2", "PLACE-sandwich": "baxter",
           "PLACE-apple": "baxter", "PLACE-burger": "baxter"}
HOGS = 2
AGE = re.compile(r"claimed on grasp scores (-?[\d.]+) s old")
# simulated s between two world states at --speed 10: how far a robot's copy of its newest scores may lag the
# world's, for the moment between the two receiving them
STATE_SIM_S = 10 / MAX_STATE_HZ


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
    ages = [float(m.group(1)) for robot in ("pr2", "baxter")
            for m in AGE.finditer((out / f"{robot}.log").read_text())]
    assert len(ages) >= len(PAPER_1), "every behavior was claimed on grasp scores"
    assert max(ages) <= SCORE_STALE_SIM_S + STATE_SIM_S, f"a robot decided on grasp scores {max(ages):.2f} s old"
    waits = [line for line in (out / "world.log").read_text().splitlines() if "waits at" in line]
    assert waits, "the world never waited for grasp scores beside the hogs: the test did not load the machine"
