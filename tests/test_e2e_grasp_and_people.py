"""End to end with every process kind: grasp modules steering allocation, and a person the robots watch."""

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

ROOT = Path(__file__).resolve().parent.parent
SMALL = ROOT / "tests" / "scenarios" / "failed-action-small.yaml"  # the shipped failed-action, three objects


def _run(tmp_path: Path, *args: str) -> tuple[subprocess.CompletedProcess, Path, str]:
    team = "e2e" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "run", "--no-record", *args, "--out", str(out), "--team", team, "--timeout",
        "240"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    return r, out, team


def _events(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


@pytest.mark.timeout(300)
def test_human_robot_task_with_a_watched_person(tmp_path: Path) -> None:
    """Robots and a scripted person share the paper's human-robot task; robots learn the person's intent from the
    hand alone. The run completes, robots never overlap, nothing is done twice, and a robot and the person share
    a behavior no longer than a dialog takes."""
    r, out, team = _run(tmp_path, "human-robot", "--speed", "3", "--seed", "3")
    assert r.returncode == 0 and "hrteam: success" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    events = _events(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["violations"] == [], summary
    task = load_scenario(SHIPPED / "human-robot.yaml").task
    assert check(task, events, people={"human"}, person_overlap_s=3.0) == []
    truths = [e for e in events if e.get("truth")]
    assert [t["truth"] for t in truths][:1] == ["reaching"], truths
    models = {e["agent"] for e in events if "/model:" in e["agent"]}
    assert models == {"pr2/model:human", "baxter/model:human"}, models
    assert any(e.get("kind") == "intent" for e in events), "no robot recognised any intent"
    people = summary["people"]
    assert people["reaches"] >= 1 and set(people["dialogs"]) == {"asked", "continue", "concede", "timed_out"}
    questions = [e for e in events if e.get("kind") == "question"]
    for a in questions:
        for b in questions:
            same_conflict = a["node"] == b["node"] and a["agent"] != b["agent"] and abs(a["t"] - b["t"]) < 3.0
            assert not same_conflict, f"two robots asked about one conflict: {a} {b}"
    robot_spans = [iv for iv in working_intervals(events) if iv.agent in ("pr2", "baxter")]
    assert robot_spans, "the robots did nothing"
    assert processes_with(team) == []


@pytest.mark.timeout(400)
def test_compare_failed_action_distance_fails_and_recovers_grasp_score_avoids(tmp_path: Path) -> None:
    """`hrteam compare`: by distance pr2 fails the too-wide sandwich, the failure is noticed and the sandwich
    handed to baxter (whose grasp on a knocked sandwich may itself fail); with the grasp score pr2 goes for it
    only when its grasp module scores it above the threshold. Both timelines land in one picture."""
    team = "cmp" + uuid.uuid4().hex[:8]
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "cli", "compare", str(SMALL), "--speed", "10", "--out", str(out),
                        "--team", team, "--timeout", "180", "--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=380)
    assert "PLACE-sandwich" in r.stdout and "distance-and-grasp" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    task = load_scenario(SMALL).task

    for metric in ("distance", "distance-and-grasp"):  # each run's own recording, of its own run
        run_id = json.loads((out / metric / "summary.json").read_text())["recording"]["run_id"]
        assert (out / metric / "recording.rrd").stat().st_size > 0 and run_id

    by_distance = _events(out / "distance")
    assert check(task, by_distance, require_complete=False) == []
    tries = [(iv.agent, iv.finished) for iv in working_intervals(by_distance) if iv.node == "PLACE-sandwich"]
    assert tries[0] == ("pr2", False) and "baxter" in {agent for agent, _ in tries[1:]}, tries  # handed over
    failed = [e for e in by_distance
              if e["agent"] == "pr2" and e["node"] == "PLACE-sandwich" and "failed" in e.get("detail", "")]
    assert failed and "too wide" in failed[0]["detail"], failed

    with_grasp = _events(out / "distance-and-grasp")
    kinds = {v.kind for v in check(task, with_grasp)}
    assert not kinds & {"overlap", "done-twice", "then-order", "or-exclusive"}, kinds
    # pr2 goes for the sandwich only on a published score above the threshold: allocation follows the score.
    # (Partial crops, e.g. the sandwich half hidden by baxter's arm, can still score it high: issue 3.)
    rows = list(csv.DictReader((out / "distance-and-grasp" / "grasp_scores.csv").open()))
    for row in rows:
        if row["object"] == "sandwich" and row["allocated_to"] == "pr2":
            assert row["pr2"] and float(row["pr2"]) >= 20, row
    assert (out / "compare.png").stat().st_size > 10_000
    assert "pr2 FAILED -> baxter" in r.stdout
    assert processes_with(team + "-distance") == [] and processes_with(team + "-distance-and-grasp") == []
