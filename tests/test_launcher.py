"""The launcher ends every child it started: when a teammate dies, and on Ctrl-C."""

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
from conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent


def _start(tmp_path: Path, team: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "run", "multi-robot-1", "--speed", "1", "--out", str(tmp_path / "run"),
         "--team", team, "--timeout", "120"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_for_work(tmp_path: Path, launcher: subprocess.Popen, deadline: float = 60) -> None:
    events = tmp_path / "run" / "events.jsonl"
    end = time.monotonic() + deadline
    while time.monotonic() < end and launcher.poll() is None:
        if events.exists() and any(json.loads(x)["state"] == "working" for x in events.read_text().splitlines()):
            return
        time.sleep(0.1)
    raise AssertionError("no teammate started working")


@pytest.mark.timeout(150)
def test_dead_teammate_stops_the_run_with_a_clear_message(tmp_path: Path) -> None:
    team = "kill" + uuid.uuid4().hex[:8]
    launcher = _start(tmp_path, team)
    try:
        _wait_for_work(tmp_path, launcher)
        victim = [pid for pid, args in processes_with(team) if " robot pr2 " in f" {args} "]
        assert victim, processes_with(team)
        os.kill(victim[0], signal.SIGKILL)
        out, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 1, out + err
    assert "pr2 died" in out, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["success"] is False and "pr2 died" in summary["ended"]
    time.sleep(0.5)
    assert processes_with(team) == []


@pytest.mark.timeout(150)
def test_ctrl_c_ends_every_child(tmp_path: Path) -> None:
    team = "sigint" + uuid.uuid4().hex[:8]
    launcher = _start(tmp_path, team)
    try:
        _wait_for_work(tmp_path, launcher)
        children = [pid for pid, _ in processes_with(team) if pid != launcher.pid]
        assert len(children) == 5, processes_with(team)  # world, two grasp modules, two robots
        launcher.send_signal(signal.SIGINT)
        out, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 130, out + err
    assert "Traceback" not in err, err
    time.sleep(0.5)
    assert processes_with(team) == []
    assert (tmp_path / "run" / "summary.json").exists()
