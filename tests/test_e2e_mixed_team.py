"""End to end: `hrteam run mixed-team` with the grasp score: a Panda, an iiwa, an xArm6 and a Panda on a Husky,
each a real process with its grasp module, around one world server. The task completes with no overlap, and every
object goes to a robot able to take it: the 6 kg kettlebell only to the iiwa (its payload is 7 kg; the Panda's 3
and the xArm6's 5), and the objects at the table's free end to the mobile manipulator, which drove there."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from agents.invariants import check, working_intervals
from scenarios.schema import SHIPPED, load_scenario
from tests.conftest import processes_with
from tests.test_e2e_multi_robot import assert_each_went_to_a_robot_that_can_grasp_it

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.timeout(300)
def test_the_mixed_team_completes_and_each_object_goes_to_a_robot_able_to_take_it(tmp_path: Path) -> None:
    team = "e2e" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "run", "--no-record", "mixed-team", "--metric", "distance-and-grasp",
         "--speed", "10", "--out", str(out), "--team", team, "--timeout", "240"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(out.glob("*.log")))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:] + logs
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    scenario = load_scenario(SHIPPED / "mixed-team.yaml")
    assert summary["success"] is True, summary
    assert check(scenario.task, events) == []  # no behavior worked by two, each done once, constraints kept
    done = summary["allocation"]
    assert ("PLACE-orange" in done) != ("PLACE-apple" in done)
    assert done["PLACE-kettlebell"] == "kuka", done
    assert set(done.values()) == {"franka", "kuka", "ufactory", "husky"}, f"every robot placed something: {done}"
    tried = {(iv.agent, iv.node) for iv in working_intervals(events)}
    assert not {a for a, node in tried if node == "PLACE-kettlebell"} - {"kuka"}, "over its payload"
    rows = list(csv.DictReader((out / "grasp_scores.csv").open()))
    assert_each_went_to_a_robot_that_can_grasp_it(out, rows, scenario.metric.min_grasp_score)
    world_log = (out / "world.log").read_text()
    husky_placed = [line for line in world_log.splitlines() if " husky " in line and ": placed" in line]
    assert husky_placed and any("drove" in line for line in husky_placed), husky_placed
    assert processes_with(team) == [], "child processes outlived the run"
