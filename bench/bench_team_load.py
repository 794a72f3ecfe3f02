"""CPU share of the whole team and camera-to-score latency during a full `hrteam run` (real processes), with and
without the run's recording (recording.rrd, every process logging into it), in the same sitting.

Runs a scenario with the grasp metric, samples every descendant process's CPU time from /proc, and reads
each grasp module's per-frame latency (world render start to scores ready) from its log. With ``--record both``
(the default) each seed runs without and then with the recording, and the figures are given for each, with the
CPU ratio and whether the allocations differ. Prints figures; asserts nothing.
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


def once(scenario: str, speed: float, seed: int, record: bool = False
         ) -> tuple[dict[str, float], float, list[float], dict]:
    """CPU seconds per role, wall seconds, per-frame latencies (ms) and the run's summary (with the recording's
    size in bytes as ``recording_bytes``, and the team's CPU seconds from the first behavior worked on, past its
    processes' start-up, as ``working_cpu_s``)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "cli", "run", scenario, "--metric", "distance-and-grasp", "--speed",
               str(speed), "--seed", str(seed), "--out", tmp, "--quiet", "--timeout", "600",
               *([] if record else ["--no-record"])]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        last: dict[int, tuple[str, float]] = {}
        events = Path(tmp) / "events.jsonl"
        at_first_event: float | None = None
        try:
            while proc.poll() is None:
                if at_first_event is None and events.exists() and '"working"' in events.read_text():
                    at_first_event = sum(cpu for _, cpu in last.values())  # a teammate at work: all have started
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
        rrd = Path(tmp) / "recording.rrd"
        summary["recording_bytes"] = rrd.stat().st_size if rrd.exists() else 0
        summary["working_cpu_s"] = sum(roles.values()) - (at_first_event or 0.0)
    return roles, wall, latencies, summary


class Condition:
    """The figures of one condition (recording on or off) over its runs."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.shares: list[float] = []
        self.cpu: list[float] = []
        self.walls: list[float] = []
        self.lat: list[float] = []
        self.per_role: dict[str, list[float]] = {}
        self.allocations: dict[int, dict] = {}
        self.bytes: list[int] = []
        self.working: list[float] = []

    def add(self, seed: int, roles: dict[str, float], wall: float, lat: list[float], summary: dict) -> None:
        cores = os.cpu_count() or 1
        total = sum(roles.values())
        self.shares.append(total / wall / cores)
        self.cpu.append(total)
        self.walls.append(wall)
        self.lat.extend(lat)
        self.allocations[seed] = summary.get("allocation", {})
        self.bytes.append(summary.get("recording_bytes", 0))
        self.working.append(summary["working_cpu_s"])
        for role, cpu in roles.items():
            self.per_role.setdefault(role, []).append(cpu / wall)
        outcome = "complete" if summary.get("success") else f"not complete ({summary.get('ended')})"
        print(f"{self.label} seed {seed}: {wall:.1f} s wall, {outcome}, team CPU {total:.1f} s"
              f" = {100 * total / wall / cores:.0f} % of {cores} cores; {len(lat)} scored frames"
              + (f", camera to score median {statistics.median(lat):.0f} ms" if lat else "")
              + (f"; recording {summary['recording_bytes'] / 1e6:.1f} MB" if summary.get("recording_bytes") else ""),
              flush=True)

    def report(self) -> None:
        cores = os.cpu_count() or 1
        print(f"  {self.label}: whole team CPU median {statistics.median(self.cpu):.1f} s a run "
              f"({statistics.median(self.working):.1f} s from the first work on), share "
              f"{100 * statistics.median(self.shares):5.1f} % of {cores} cores (wall median "
              f"{statistics.median(self.walls):.1f} s)" + (f", recording median "
                                                            f"{statistics.median(self.bytes) / 1e6:.1f} MB"
                                                            if any(self.bytes) else ""))
        for role, vals in sorted(self.per_role.items(), key=lambda kv: -statistics.median(kv[1])):
            print(f"    {role:24s} {100 * statistics.median(vals):5.1f} % of one core")
        if self.lat:
            q = statistics.quantiles(self.lat, n=10)
            print(f"    camera to score (render start to scores ready), {len(self.lat)} frames:"
                  f" median {statistics.median(self.lat):.0f} ms, p90 {q[-1]:.0f} ms, max {max(self.lat):.0f} ms")
        else:
            print("    no scored frames found in the grasp modules' logs")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--record", choices=("both", "on", "off"), default="both",
                    help="with the run's recording, without, or each seed both ways (off first)")
    args = ap.parse_args()
    modes = {"both": (False, True), "on": (True,), "off": (False,)}[args.record]
    conditions = {m: Condition("recording" if m else "no recording") for m in modes}
    for i in range(args.runs):
        for m in modes:
            conditions[m].add(i, *once(args.scenario, args.speed, i, record=m))
    print(f"{args.scenario} with distance-and-grasp at --speed {args.speed:g}, {args.runs} runs each")
    for c in conditions.values():
        c.report()
    if len(conditions) == 2:
        off, on = conditions[False], conditions[True]
        ratio = statistics.median(a / b for a, b in zip(on.cpu, off.cpu, strict=True))
        working = statistics.median(a / b for a, b in zip(on.working, off.working, strict=True))
        same = sum(on.allocations[s] == off.allocations[s] for s in off.allocations)
        print(f"  recording costs {100 * (ratio - 1):+.1f} % team CPU over the whole run, {100 * (working - 1):+.1f} % "
              f"from the first work on (medians of per-seed ratios); allocations the same in "
              f"{same}/{len(off.allocations)} seeds")


if __name__ == "__main__":
    main()
