"""End to end: `hrteam run` on the multi-robot task with the grasp score, a real world server, two robot
processes and their grasp modules. The task succeeds and allocation follows ability: pr2, whose sideways jaws
cannot hold the sandwich or the orange, never sets out for either."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from agents.invariants import check, working_intervals
from scenarios.schema import SHIPPED, load_scenario
from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent
FRAME_LINE = re.compile(r"frame \d+: (.*) \(\d+ ms")


def published_scores(log: Path) -> dict[str, float]:
    """object -> the highest score a grasp module published for it, from its log's line per frame scored."""
    best: dict[str, float] = {}
    for line in FRAME_LINE.finditer(log.read_text()):
        for item in line.group(1).split(", "):
            name, score = item.rsplit(" ", 1)
            best[name] = max(best.get(name, 0.0), float(score))
    return best


def assert_each_went_to_a_robot_that_can_grasp_it(out: Path, rows: list[dict[str, str]], minimum: float) -> None:
    """Each allocated object's robot scored it at least ``minimum``: in grasp_scores.csv, its score when allocated;
    where the recorder had not yet heard that robot's grasp module (the cell is empty), the best score its module
    published, since a robot claims only on a score its module published."""
    published = {robot: published_scores(out / f"grasp-{robot}.log") for robot in {r["allocated_to"] for r in rows}}
    for row in rows:
        robot = row["allocated_to"]
        score = float(row[robot]) if row[robot] else published[robot].get(row["object"], 0.0)
        assert score >= minimum, (row, published[robot])


@pytest.mark.timeout(300)
def test_multi_robot_task_completes_and_the_sideways_robot_keeps_off_what_it_cannot_hold(tmp_path: Path) -> None:
    team = "e2e" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "run", "--no-record", "multi-robot-1", "--metric", "distance-and-grasp",
         "--speed", "10",
         "--out", str(out), "--team", team, "--timeout", "240"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(out.glob("*.log")))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:] + logs
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    scenario = load_scenario(SHIPPED / "multi-robot-1.yaml")
    task = scenario.task

    assert summary["success"] is True and summary["metric"] == "distance-and-grasp", summary
    assert check(task, events) == []
    behaviors = {n.label for _, n in task.walk() if n.type == "PLACE"}
    done = summary["allocation"]
    assert len(done) == len(behaviors) - 1  # one fruit, not both
    assert ("PLACE-orange" in done) != ("PLACE-apple" in done)
    assert set(done.values()) <= {"pr2", "baxter"}, done  # which robot wins each claim race is timing
    for row in events:
        assert set(row) >= {"t", "agent", "node", "state"} and row["state"] in ("inactive", "active", "working", "done")
    for agent in ("pr2", "baxter"):
        final = {e["node"]: e["state"] for e in events if e["agent"] == agent}
        assert all(final.get(b) == "done" for b in done), (agent, final)
    assert all(iv.end != float("inf") for iv in working_intervals(events)), "a teammate was still working at the end"
    assert summary["makespan_s"] > 0 and isinstance(summary["conflicts"], int)
    assert "done 6/6" in r.stdout
    # the achieved speed, live and in the summary; the world never runs ahead of --speed
    assert re.search(r"\| speed \d+\.\dx now, \d+\.\dx overall \(asked 10x\)", r.stdout), r.stdout[-2000:]
    assert 0 < summary["speed_achieved"] <= 10 * 1.05, summary
    assert "x the wall clock (asked 10x)" in r.stdout

    pr2_tried = {iv.node for iv in working_intervals(events) if iv.agent == "pr2"}
    assert not pr2_tried & {"PLACE-sandwich", "PLACE-orange"}, pr2_tried
    rows = list(csv.DictReader((out / "grasp_scores.csv").open()))
    assert {row["object"] for row in rows} == {b.removeprefix("PLACE-") for b in done}, rows
    assert all(row["allocated_to"] in ("pr2", "baxter") for row in rows), rows
    minimum = scenario.metric.min_grasp_score
    for row in rows:
        if row["object"] in ("sandwich", "orange") and row["pr2"]:
            assert float(row["pr2"]) < minimum, row
    assert_each_went_to_a_robot_that_can_grasp_it(out, rows, minimum)
    assert (out / "timeline.png").stat().st_size > 10_000
    assert processes_with(team) == [], "child processes outlived the run"
