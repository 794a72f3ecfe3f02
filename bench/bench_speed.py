"""Achieved speed of whole runs: simulated seconds per wall second of `hrteam run SCENARIO --speed X`.

Each scenario runs --runs times (seeds 1, 2, ...) with real processes; the figure is read from the run's
events (simulated time against the launcher's wall clock, from the first event to the last), so it is the
same measure on code that predates summary.json's ``speed_achieved`` (give such a checkout as --repo to
measure before and after in one sitting). Prints medians; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.speed import team_speed  # noqa: E402

SCENARIOS = ("paper-1", "paper-2", "paper-3", "bench/scenarios/three-robots.yaml", "bench/scenarios/four-robots.yaml")


def achieved(events: Path) -> float | None:
    """``agents.speed.team_speed`` of a run's events file (between its first and last event with a simulated time)."""
    return team_speed(json.loads(line) for line in events.read_text().splitlines() if line.strip())


def run_once(repo: Path, scenario: str, speed: float, seed: int, metric: str | None) -> tuple[float | None, bool]:
    """One run in ``repo``'s code: (achieved speed, success)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        path = str((ROOT / scenario).resolve()) if scenario.endswith(".yaml") else scenario
        cmd = [sys.executable, "-m", "cli", "run", path, "--speed", str(speed), "--seed", str(seed), "--quiet",
               "--out", str(out), "--timeout", "600"]
        cmd += ["--metric", metric] if metric else []
        subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=700, check=False)
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        events = out / "events.jsonl"
        return (achieved(events) if events.exists() else None), bool(summary.get("success"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--metric", default=None, help="override every scenario's metric")
    ap.add_argument("--repo", type=Path, action="append", default=None,
                    help="checkout whose code runs (repeatable: each is measured, interleaved; default this one)")
    a = ap.parse_args()
    repos = [r.resolve() for r in (a.repo or [ROOT])]
    print(f"achieved speed at --speed {a.speed:g}, median of {a.runs} runs (seeds 1..{a.runs}); simulated s per wall s")
    for scenario in a.scenarios:
        figures: dict[Path, list[float]] = {r: [] for r in repos}
        ok: dict[Path, int] = {r: 0 for r in repos}
        for seed in range(1, a.runs + 1):
            for repo in repos:  # interleaved, so load drifts hit every checkout alike
                speed, success = run_once(repo, scenario, a.speed, seed, a.metric)
                if speed is not None:
                    figures[repo].append(speed)
                ok[repo] += success
        for repo in repos:
            xs = figures[repo]
            med = f"{statistics.median(xs):5.2f}x [{min(xs):.2f}-{max(xs):.2f}]" if xs else "  -"
            print(f"  {scenario:42s} {repo.name:14s} {med}  completed {ok[repo]}/{a.runs}", flush=True)


if __name__ == "__main__":
    main()
