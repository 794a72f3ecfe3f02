"""What perception costs: a grasp module's CPU share on a still table, and full runs' grasp-module CPU and achieved
speed, for one source tree (``--root``, default this one) so that two trees are measured in one sitting.

Still table: the world server and one grasp module alone (no robots, so nothing moves) on a private team and port,
the module's CPU sampled from /proc over ``--still-s`` wall seconds after a warm-up. Runs: `cli run SCENARIO
--speed S` ``--runs`` times; each grasp module's CPU over the run (which picks), and summary.json's
``speed_achieved``. Prints medians; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.speed import cpu_seconds, descendants  # noqa: E402

WARMUP_WALL_S = 180.0  # at most this long for the module to come up and settle (a loaded machine is slow)
SETTLE_WALL_S = 20.0
SAMPLE_WALL_S = 0.5




def _is_grasp(pid: int) -> bool:
    try:
        words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return b"cli" in words and b"grasp" in words


def _frames(log: Path) -> int:
    try:
        return sum(1 for line in log.read_text(errors="replace").splitlines() if " frame " in line and " ms, " in line)
    except OSError:
        return 0


def still(root: Path, scenario: str, robot: str, speed: float, seconds: float, port: int) -> tuple[float, int]:
    """One grasp module's CPU share (of one core) while the world stands still, and how many frames it rendered
    and scored in that window (a module that renders its own camera renders none of a still world). The window
    starts ``SETTLE_WALL_S`` after the module's first scored frame (up, past its first full scorings)."""
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--team", f"bench-still-{os.getpid()}-{port}"]
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "grasp.log"
        world = subprocess.Popen([sys.executable, "-m", "cli", "world", scenario, "--listen", endpoint, "--speed",
                                  str(speed), *common], cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with log.open("w") as out:
            grasp = subprocess.Popen([sys.executable, "-m", "cli", "grasp", robot, scenario, "--connect", endpoint,
                                      "-v", *common], cwd=root, stdout=out, stderr=out)
        try:
            deadline = time.perf_counter() + WARMUP_WALL_S
            while _frames(log) < 1 and time.perf_counter() < deadline:
                time.sleep(SAMPLE_WALL_S)
            time.sleep(SETTLE_WALL_S)
            c0, f0, t0 = cpu_seconds(grasp.pid), _frames(log), time.perf_counter()
            time.sleep(seconds)
            c1, f1, t1 = cpu_seconds(grasp.pid), _frames(log), time.perf_counter()
            if c0 is None or c1 is None or grasp.poll() is not None or world.poll() is not None or f0 < 1:
                raise RuntimeError("the world or the grasp module ended early, or no frame was scored")
            return (c1 - c0) / (t1 - t0), f1 - f0
        finally:
            for proc in (grasp, world):
                proc.terminate()
            for proc in (grasp, world):
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()


def run(root: Path, scenario: str, speed: float, seed: int) -> tuple[float | None, list[float]]:
    """One full run: its achieved speed and each grasp module's CPU share over it."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "cli", "run", scenario, "--speed", str(speed), "--seed", str(seed), "--out", tmp,
               "--quiet", "--timeout", "600"]
        proc = subprocess.Popen(cmd, cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seen: dict[int, tuple[float, float, float]] = {}  # grasp pid -> (first cpu, first t, last cpu) ...
        last_t: dict[int, float] = {}
        try:
            while proc.poll() is None:
                now = time.perf_counter()
                for pid in descendants(proc.pid):
                    if pid in seen or _is_grasp(pid):
                        cpu = cpu_seconds(pid)
                        if cpu is not None:
                            first = seen.get(pid, (cpu, now, cpu))
                            seen[pid] = (first[0], first[1], cpu)
                            last_t[pid] = now
                time.sleep(SAMPLE_WALL_S)
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(15)
        shares = [(c1 - c0) / (last_t[pid] - t0) for pid, (c0, t0, c1) in seen.items() if last_t[pid] > t0 + 1.0]
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    return summary.get("speed_achieved"), shares


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--root", type=Path, default=ROOT, help="source tree to measure (default: this one)")
    ap.add_argument("--scenarios", nargs="*", default=["tests/scenarios/two-robots-small.yaml", "paper-1"])
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--still-s", type=float, default=20.0)
    ap.add_argument("--still-runs", type=int, default=2)
    ap.add_argument("--port", type=int, default=17931)
    args = ap.parse_args()
    root = args.root.resolve()
    print(f"tree {root}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.still_s > 0:
        got = [still(root, "paper-1", "pr2", args.speed, args.still_s, args.port + i) for i in range(args.still_runs)]
        shares, frames = [g[0] for g in got], [g[1] for g in got]
        print(f"  still table (paper-1, pr2's module, --speed {args.speed:g}, {args.still_s:g} s): median"
              f" {100 * statistics.median(shares):.1f} % of a core ({', '.join(f'{100 * s:.1f}' for s in shares)});"
              f" frames scored in the window: {', '.join(str(f) for f in frames)}")
    for scenario in args.scenarios:
        speeds, cpus = [], []
        for i in range(args.runs):
            achieved, shares = run(root, scenario, args.speed, i)
            if achieved is not None:
                speeds.append(float(achieved))
            cpus.extend(shares)
        speed = f"{statistics.median(speeds):.2f}x ({', '.join(f'{s:.2f}' for s in speeds)})" if speeds else "n/a"
        cpu = f"{100 * statistics.median(cpus):.0f} % of a core" if cpus else "n/a"
        print(f"  {scenario} at --speed {args.speed:g}, {args.runs} runs: achieved median {speed};"
              f" grasp module over the run (picking) median {cpu}")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
