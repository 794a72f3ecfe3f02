"""The launcher ends every child it started: when a teammate dies, on Ctrl-C, and when the launcher itself is killed;
robots that crash together are each reported while a robot that can finish runs on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent


SMALL = str(ROOT / "tests" / "scenarios" / "two-robots-small.yaml")
THREE = str(ROOT / "tests" / "scenarios" / "three-robots-small.yaml")


def _start(tmp_path: Path, team: str, scenario: str = SMALL, record: bool = False) -> subprocess.Popen:
    """``hrteam run`` of ``scenario``; with ``record``, also its rerun recorder (whose end these tests check)."""
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "run", scenario, "--speed", "10", "--out", str(tmp_path / "run"),
         "--team", team, "--timeout", "120", *([] if record else ["--no-record"])],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_for_work(tmp_path: Path, launcher: subprocess.Popen, deadline: float = 60, agent: str | None = None) -> None:
    """Until a teammate (``agent``, if given) is seen working in the run's events."""
    events = tmp_path / "run" / "events.jsonl"
    end = time.monotonic() + deadline
    while time.monotonic() < end and launcher.poll() is None:
        rows = [json.loads(x) for x in events.read_text().splitlines()] if events.exists() else []
        if any(r["state"] == "working" and agent in (None, r["agent"]) for r in rows):
            return
        time.sleep(0.1)
    raise AssertionError("no teammate started working")


@pytest.mark.timeout(150)
def test_a_crashed_robot_is_reported_and_the_team_finishes_without_it(tmp_path: Path) -> None:
    """kill -9 of a robot that `hrteam run` did not plan: the run says so at once and at the end, the other robot
    finishes the task (its claims released, its work returned), and nothing is left running."""
    team = "kill" + uuid.uuid4().hex[:8]
    launcher = _start(tmp_path, team)
    try:
        _wait_for_work(tmp_path, launcher, agent="pr2")  # killed mid-behavior, so that there is work to hand over
        victim = [pid for pid, args in processes_with(team) if " robot pr2 " in f" {args} "]
        assert victim, processes_with(team)
        os.kill(victim[0], signal.SIGKILL)
        out, err = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert "pr2 died (exit -9" in out and "the team carries on without it" in out, out + err
    assert "hrteam: crashed mid-run: pr2 died" in out, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["success"] is True and launcher.returncode == 0, out + err
    assert summary["crashed"] and "pr2 died" in summary["crashed"][0] and summary["left"] == ["pr2"], summary
    time.sleep(0.5)
    assert processes_with(team) == []


def _recording(tmp_path: Path) -> str:
    """What the run's rerun recorder has on its command line."""
    return str(tmp_path / "run" / "recording.rrd")


def _signal_the_launcher(tmp_path: Path, team: str, sig: signal.Signals) -> tuple[subprocess.Popen, str, str]:
    """A launch signalled ``sig`` once a teammate works (every child then running); the launcher, its output."""
    launcher = _start(tmp_path, team, record=True)
    try:
        _wait_for_work(tmp_path, launcher)
        children = [pid for pid, _ in processes_with(team) if pid != launcher.pid]
        assert len(children) == 5, processes_with(team)  # world, two grasp modules, two robots
        assert len(processes_with(_recording(tmp_path))) == 1, "no rerun recorder"
        launcher.send_signal(sig)
        out, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    return launcher, out, err


@pytest.mark.timeout(150)
def test_ctrl_c_ends_every_child(tmp_path: Path) -> None:
    team = "sigint" + uuid.uuid4().hex[:8]
    launcher, out, err = _signal_the_launcher(tmp_path, team, signal.SIGINT)
    assert launcher.returncode == 130, out + err
    assert "Traceback" not in err, err
    time.sleep(0.5)
    assert processes_with(team) == [] and processes_with(_recording(tmp_path)) == []
    assert (tmp_path / "run" / "summary.json").exists()


@pytest.mark.timeout(150)
def test_two_robots_crashing_in_the_same_instant_are_both_reported_and_the_third_finishes(tmp_path: Path) -> None:
    """kill -9 of pr2 and baxter at once, while tiago (who can do the whole task alone) works: the launcher sees
    both gone in one look, reports each, and the run goes on to complete."""
    team = "twokill" + uuid.uuid4().hex[:8]
    launcher = _start(tmp_path, team, THREE)
    try:
        _wait_for_work(tmp_path, launcher, agent="tiago")
        victims = [pid for pid, args in processes_with(team)
                   if any(f" robot {name} " in f" {args} " for name in ("pr2", "baxter"))]
        assert len(victims) == 2, processes_with(team)
        for pid in victims:
            os.kill(pid, signal.SIGKILL)
        out, err = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert "hrteam: success: complete" in out and launcher.returncode == 0, out + err
    for name in ("pr2", "baxter"):
        assert f"hrteam: crashed mid-run: {name} died (exit -9" in out, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["success"] is True and summary["left"] == [], summary  # neither held work when killed
    assert sorted(why.split()[0] for why in summary["crashed"]) == ["baxter", "pr2"], summary
    time.sleep(0.5)
    assert processes_with(team) == []


@pytest.mark.timeout(150)
def test_kill_9_of_the_launcher_ends_every_child(tmp_path: Path) -> None:
    """The launcher killed outright runs no clean-up of its own: each child, told at start-up, ends with it."""
    team = "orphan" + uuid.uuid4().hex[:8]
    try:
        launcher, _, _ = _signal_the_launcher(tmp_path, team, signal.SIGKILL)
        assert launcher.returncode == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while (processes_with(team) or processes_with(_recording(tmp_path))) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = processes_with(team) + processes_with(_recording(tmp_path))
    finally:
        for pid, _ in processes_with(team) + processes_with(_recording(tmp_path)):  # not to leave them to others
            os.kill(pid, signal.SIGKILL)
    assert left == []
