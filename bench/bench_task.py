"""Wall time of the whole multi-robot task through `hrteam run` (real processes) at --speed 10.

Prints the median and spread over a few runs, and the simulated makespan; asserts nothing.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = 3


def once(speed: float) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "cli", "run", "multi-robot-1", "--speed", str(speed), "--out", tmp, "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=600,
        )
        wall = time.perf_counter() - t0
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    if r.returncode != 0:
        print(f"run failed: {summary.get('ended')}", file=sys.stderr)
    return wall, summary


def main() -> None:
    speed = 10.0
    results = [once(speed) for _ in range(RUNS)]
    walls = [w for w, _ in results]
    makespans = [s["makespan_s"] for _, s in results if s["makespan_s"]]
    sims = [s["makespan_sim_s"] for _, s in results if s.get("makespan_sim_s")]
    ok = sum(1 for _, s in results if s["success"])
    print(f"multi-robot-1 at --speed {speed:g}, {RUNS} runs, {ok}/{RUNS} succeeded")
    print(f"  whole command wall time   median {statistics.median(walls):6.2f} s  "
          f"(min {min(walls):.2f}, max {max(walls):.2f})")
    if makespans:
        print(f"  task makespan (wall)      median {statistics.median(makespans):6.2f} s")
    if sims:
        print(f"  last placement at sim time median {statistics.median(sims):6.2f} s")


if __name__ == "__main__":
    main()
