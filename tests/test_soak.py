"""``hrteam soak``: episodes under injected faults, each checked against the invariants; and its report's arithmetic."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from agents.invariants import check
from agents.soak import Episode, SoakReport, injected_counts, percentile
from scenarios.schema import load_scenario
from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent
SMALL = Path(__file__).resolve().parent / "scenarios" / "two-robots-small.yaml"


def _episode(seed: int, success: bool = True, ended: str = "complete", violations: tuple[str, ...] = (),
             makespan: float | None = 20.0) -> Episode:
    return Episode(seed=seed, success=success, ended=ended, makespan_sim_s=makespan, violations=violations,
                   claims_lost=1, sent=100, lost=5, left=(), out_dir=Path("."))


def test_report_counts_completions_violations_with_their_seeds_and_hangs() -> None:
    report = SoakReport("multi-robot-1", "latency 50±20 ms")
    report.episodes = [
        _episode(0),
        _episode(1, success=False, ended="complete", violations=("overlap: pr2 and baxter on PLACE-cup",)),
        _episode(2, success=False, ended="baxter: task cannot complete: no progress"),
        _episode(3, success=False, ended="timeout after 300s", makespan=None),
        _episode(4, makespan=30.0),
    ]
    text = report.text()
    assert "completed      2/5" in text
    assert "overlap: 1 (seeds 1)" in text
    assert "hangs/crashes  1" in text and "seed 3: timeout" in text
    assert "clean failures 1" in text
    assert "injected lost  25 of 500" in text
    assert "median 25.0 s" in text
    assert not report.ok
    report.episodes = [_episode(0), _episode(2, success=False, ended="pr2: task cannot complete: x")]
    assert report.ok  # a clean, reported failure is not a violation
    crash = _episode(5)
    report.episodes = [_episode(0), Episode(**{**crash.__dict__, "crashed": ("pr2 died (exit -11, see pr2.log)",)})]
    assert not report.ok and "seed 5: pr2 died (exit -11" in report.text()  # the team finishing hides no crash


def test_percentile_and_fault_log_lines(tmp_path: Path) -> None:
    assert percentile([1.0, 2.0, 3.0, 4.0], 0.5) == 2.5
    assert percentile([5.0], 0.95) == 5.0
    (tmp_path / "pr2.log").write_text("x\n... faults injected: sent 40 lost 2 duplicated 1 delayed 30 reordered 0\n")
    (tmp_path / "world.log").write_text("faults injected: sent 60 lost 3 duplicated 0 delayed 50 reordered 1\n")
    assert injected_counts(tmp_path) == (100, 5)


def test_soak_options_are_checked() -> None:
    for args in (["--kill", "nobody@3"], ["--kill", "pr2@soon"], ["--loss", "2"], ["--runs", "0"]):
        r = subprocess.run([sys.executable, "-m", "cli", "soak", "multi-robot-1", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "error:" in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.timeout(420)
def test_short_soak_with_latency_loss_duplication_and_reordering(tmp_path: Path) -> None:
    team = "soak" + uuid.uuid4().hex[:8]
    out = tmp_path / "soak"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "soak", str(SMALL), "--runs", "1", "--speed", "10", "--seed", "5",
         "--latency", "50", "--jitter", "20", "--loss", "0.05", "--dup", "0.01", "--reorder", "0.01",
         "--out", str(out), "--team", team, "--timeout", "120"],
        cwd=ROOT, capture_output=True, text=True, timeout=400,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "violations     0" in r.stdout and "hangs/crashes  0" in r.stdout, r.stdout
    episodes = sorted(out.glob("episode-*"))
    assert len(episodes) == 1  # more episodes, back to back: the report's tests above, and `hrteam soak` itself
    task = load_scenario(SMALL).task
    lost = 0
    for ep in episodes:
        events = [json.loads(line) for line in (ep / "events.jsonl").read_text().splitlines()]
        assert check(task, events, require_complete=False) == []  # the soak's verdict, checked independently
        lost += injected_counts(ep)[1]
    assert lost > 0, "the fault layer dropped nothing: no faults were injected"
    m = re.search(r"injected lost  (\d+) of (\d+)", r.stdout)
    assert m and int(m.group(1)) == lost
    assert processes_with(team) == []


def one_episode(tmp_path: Path, team: str, seed: int, *args: str) -> Path:
    """Run a one-episode soak of the small task with ``args``; assert it passed; its episode folder."""
    out = tmp_path / "soak"
    r = subprocess.run(
        [sys.executable, "-m", "cli", "soak", str(SMALL), "--runs", "1", "--speed", "10", "--seed", str(seed), *args,
         "--out", str(out), "--team", team, "--timeout", "150"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    (ep,) = sorted(out.glob("episode-*"))
    return ep


@pytest.mark.timeout(300)
def test_a_killed_robots_work_is_finished_by_the_other(tmp_path: Path) -> None:
    """kill -9 of a robot mid-task: its claim is released, the world stops its arm, the other robot finishes."""
    team = "kill" + uuid.uuid4().hex[:8]
    ep = one_episode(tmp_path, team, 2, "--kill", f"pr2@{KILL_AT}")
    events = [json.loads(line) for line in (ep / "events.jsonl").read_text().splitlines()]
    summary = json.loads((ep / "summary.json").read_text())
    assert summary["success"] and summary["left"] == ["pr2"], summary
    cut = [e for e in events if e.get("detail") == "left: liveliness lost"]
    assert cut and all(e["agent"] == "pr2" for e in cut), "pr2 was not working on anything when it was killed"
    for e in cut:
        finished_by = summary["allocation"][e["node"]]
        assert finished_by == "baxter", (e["node"], finished_by)
    assert processes_with(team) == []


# Simulated seconds into pr2's first behavior (a pick and place takes it about 6 s): its arm is moving the object.
KILL_AT = 2.0


@pytest.mark.timeout(300)
def test_a_restarted_robot_rejoins_and_redoes_nothing(tmp_path: Path) -> None:
    """kill -9 then restart: the new process learns the team's progress from its peer and only does what is left."""
    team = "rejoin" + uuid.uuid4().hex[:8]
    ep = one_episode(tmp_path, team, 3, "--kill", f"pr2@{KILL_AT}", "--revive-after", "3")
    summary = json.loads((ep / "summary.json").read_text())
    assert summary["success"], summary  # success includes: every behavior done exactly once, no overlap
    restarted = (ep / "pr2-restart1.log").read_text()
    assert "task complete" in restarted, restarted[-2000:]
    events = [json.loads(line) for line in (ep / "events.jsonl").read_text().splitlines()]
    killed_at = next(e["t"] for e in events if e.get("detail") == "left: liveliness lost")
    done_before = {e["node"] for e in events
                   if e.get("state") == "done" and e["agent"] == "baxter" and e["t"] < killed_at}
    redone = [e for e in events if e["agent"] == "pr2" and e["t"] > killed_at and e.get("state") == "working"
              and e["node"] in done_before]
    assert redone == []
    assert processes_with(team) == []
