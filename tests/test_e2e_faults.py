"""Fault options: checked on the command line, taken from the scenario file when the command line sets none.
(End to end under faults: ``tests/test_soak.py``.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_fault_options_are_checked() -> None:
    r = subprocess.run([sys.executable, "-m", "cli", "run", "--loss", "1.5"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--loss" in r.stderr and "Traceback" not in r.stderr


def test_scenario_faults_apply_unless_the_command_line_sets_its_own() -> None:
    from cli import TEAM_TRAFFIC, _faults
    from scenarios.schema import FaultSpec

    spec = FaultSpec(latency_ms=50, jitter_ms=20, loss=0.05, dup=0.01, reorder=0.02, keys=["hrteam/*/peer/**"])
    plan = _faults(0, 0, 0, 0, 0, [], 7, spec)
    assert (plan.latency_ms, plan.jitter_ms, plan.loss, plan.dup, plan.reorder) == (50, 20, 0.05, 0.01, 0.02)
    assert plan.keys == ("hrteam/*/peer/**",) and plan.seed == 7
    own = _faults(10, 0, 0, 0, 0, [], 7, spec)
    assert (own.latency_ms, own.loss, own.keys) == (10, 0, TEAM_TRAFFIC)
    assert not _faults(0, 0, 0, 0, 0, [], 7, FaultSpec()).active
