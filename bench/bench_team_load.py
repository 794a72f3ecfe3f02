"""CPU share of the whole team and camera-to-score latency during a full `hrteam run` (real processes).

Runs a scenario with the grasp metric, samples every descendant process's CPU time from /proc, and reads
each grasp module's per-frame latency (world render start to scores ready) from its log. Prints figures;
asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.speed import cpu_seconds, descendants  # noqa: E402

SAMPLE_WALL_S = 0.2
FRAME = re.compile(r"frame \d+: .*\((\d+) ms, (\d+) plans(?:, \d+ kept)?\)$")




def _role(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "other (ended before it was seen)"
    words = [a.decode(errors="replace") for a in argv if a]
    if "cli" in words:
        rest = words[words.index("cli") + 1:]
        if rest and rest[0] == "run":
            return "launcher (hrteam run)"
        return rest[0] if rest[:1] in (["world"], ["router"], ["recorder"]) else " ".join(rest[:2])
    return Path(words[0]).name if words else "other (ended before it was seen)"


def once(scenario: str, speed: float, seed: int) -> tuple[dict[str, float], float, list[float], dict]:
    """CPU seconds per role, wall seconds, per-frame latencies (ms) and the run's summary."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "cli", "run", scenario, "--metric", "distance-and-grasp", "--speed",
               str(speed), "--seed", str(seed), "--out", tmp, "--quiet", "--timeout", "600"]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        last: dict[int, tuple[str, float]] = {}
        try:
            while proc.poll() is None:
                for pid in descendants(proc.pid):
                    cpu = cpu_seconds(pid)
                    if cpu is not None:
                        role = last[pid][0] if pid in last else _role(pid)
                        last[pid] = (role, cpu)
                time.sleep(SAMPLE_WALL_S)
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(10)
        wall = time.perf_counter() - t0
        roles: dict[str, float] = {}
        for role, cpu in last.values():
            roles[role] = roles.get(role, 0.0) + cpu
        latencies = [
            float(m.group(1))
            for log in Path(tmp).glob("grasp-*.log")
            for line in log.read_text(errors="replace").splitlines()
            if (m := FRAME.search(line))
        ]
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    return roles, wall, latencies, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    shares, lat_all, walls = [], [], []
    per_role: dict[str, list[float]] = {}
    for i in range(args.runs):
        roles, wall, lat, summary = once(args.scenario, args.speed, i)
        total = sum(roles.values())
        shares.append(total / wall / cores)
        walls.append(wall)
        lat_all.extend(lat)
        for role, cpu in roles.items():
            per_role.setdefault(role, []).append(cpu / wall)
        outcome = "complete" if summary.get("success") else f"not complete ({summary.get('ended')})"
        print(f"run {i} (seed {i}): {wall:.1f} s wall, {outcome}, team CPU {total:.1f} s"
              f" = {100 * total / wall / cores:.0f} % of {cores} cores; {len(lat)} scored frames"
              + (f", camera to score median {statistics.median(lat):.0f} ms" if lat else ""))
    print(f"{args.scenario} with distance-and-grasp at --speed {args.speed:g}, {args.runs} runs")
    print(f"  whole team CPU share     median {100 * statistics.median(shares):5.1f} % of {cores} cores"
          f" (wall median {statistics.median(walls):.1f} s)")
    for role, vals in sorted(per_role.items(), key=lambda kv: -statistics.median(kv[1])):
        print(f"    {role:24s} {100 * statistics.median(vals):5.1f} % of one core")
    if lat_all:
        q = statistics.quantiles(lat_all, n=10)
        print(f"  camera to score (render start to scores ready), {len(lat_all)} frames:"
              f" median {statistics.median(lat_all):.0f} ms, p90 {q[-1]:.0f} ms, max {max(lat_all):.0f} ms")
    else:
        print("  no scored frames found in the grasp modules' logs")


if __name__ == "__main__":
    main()
