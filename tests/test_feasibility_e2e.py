"""A team that cannot complete ends within simulated seconds of starting, naming the object and why, and an object
that fell over is stood up rather than given up on (real processes: world, grasp modules, robots under ``hrteam
run``)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent
TIPPED = ROOT / "tests" / "scenarios" / "tipped-at-start.yaml"
FALLEN = ROOT / "tests" / "scenarios" / "fallen-at-start.yaml"
# the verdict must hold 1 s; the rest is the first checks and the world's state period
GIVES_UP_WITHIN_SIM_S = 4.0


def _run(scenario: Path, out_dir: Path, team: str) -> tuple[subprocess.CompletedProcess[str], dict]:
    launcher = subprocess.run(
        [sys.executable, "-m", "cli", "run", "--no-record", str(scenario), "--speed", "5", "--out", str(out_dir),
         "--team", team, "--timeout", "120"],
        cwd=ROOT, capture_output=True, text=True, timeout=140,
    )
    return launcher, json.loads((out_dir / "summary.json").read_text())


@pytest.mark.timeout(150)
def test_a_cup_fallen_off_the_table_ends_the_run_within_seconds_naming_it(tmp_path: Path) -> None:
    team = "fall" + uuid.uuid4().hex[:8]
    out_dir = tmp_path / "run"
    launcher, summary = _run(FALLEN, out_dir, team)
    out = launcher.stdout + launcher.stderr
    assert launcher.returncode == 1 and summary["success"] is False, out
    ended = summary["ended"]
    assert "task cannot complete" in ended and "bottle fell off the table" in ended and "PLACE-bottle" in ended, ended
    assert "cup" not in ended.split("simulated:")[1], ended  # the cup could be placed: not named
    assert f"FAILED: {ended}" in launcher.stdout, out
    gave_up = float(re.search(r"at (\d+\.\d) s simulated", ended).group(1))  # type: ignore[union-attr]
    events = [json.loads(x) for x in (out_dir / "events.jsonl").read_text().splitlines()]
    joined = min(e["sim_time"] for e in events if e.get("agent") in ("pr2", "baxter") and "sim_time" in e)
    assert gave_up - joined <= GIVES_UP_WITHIN_SIM_S, (joined, gave_up, ended)
    time.sleep(0.5)
    assert processes_with(team) == []


@pytest.mark.timeout(150)
def test_a_bottle_tipped_at_start_is_stood_up_at_its_goal_by_an_arm_that_can(tmp_path: Path) -> None:
    """It lies on its side from the start; the world stands it up as an arm carries it (``world.plan``), and
    an arm that cannot is refused it and leaves it to one that can."""
    team = "tip" + uuid.uuid4().hex[:8]
    out_dir = tmp_path / "run"
    launcher, summary = _run(TIPPED, out_dir, team)
    assert launcher.returncode == 0 and summary["success"] is True, launcher.stdout + launcher.stderr
    assert set(summary["allocation"]) == {"PLACE-cup", "PLACE-bottle"}
    world = (out_dir / "world.log").read_text()
    assert re.search(r"\b(pr2|baxter) bottle: placed", world), world[-2000:]
    time.sleep(0.5)
    assert processes_with(team) == []
