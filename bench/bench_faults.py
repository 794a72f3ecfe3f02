"""Claim resolution time and task makespan under injected latency and loss.

(a) Two teammate processes on loopback run the real PeerProtocol (default ``PeerTiming``, as robots use it)
through one Zenoh router, each with a ``FaultPlan`` in its Bus, so every message either process publishes is
delayed (latency, jitter 20 % of it) or dropped; one claims behaviors one after another and times each claim
from publish to decision. (b) Real team runs, ``hrteam run two-robots-small --speed 10`` with the same faults,
read back from ``summary.json``. Prints medians and p95s; asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.peer import PeerProtocol  # noqa: E402
from agents.team import end_processes  # noqa: E402
from agents.tree import TaskTree  # noqa: E402
from bus.config import BusConfig, loopback_endpoint  # noqa: E402
from bus.faults import FaultPlan  # noqa: E402
from bus.session import Bus  # noqa: E402
from scenarios.schema import TaskNode  # noqa: E402

LATENCIES_MS = (0.0, 10.0, 50.0, 200.0)
LOSSES = (0.0, 0.01, 0.05, 0.2)
JITTER = 0.2
WARMUP = 2
SCENARIO = ROOT / "tests" / "scenarios" / "two-robots-small.yaml"


def claims_for(latency_ms: float, claims: int) -> int:
    """Fewer claims where each one takes a long round trip, so every cell costs seconds, not minutes."""
    return max(10, claims * 3 // 8) if latency_ms >= 200 else claims


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def task(n: int) -> TaskNode:
    return TaskNode(type="AND", name="root", children=[TaskNode(type="PLACE", object=f"o{i}") for i in range(n)])


async def teammate(a: argparse.Namespace) -> None:
    """One process of a cell: r0 claims ``a.claims`` behaviors and prints the timings; r1 answers until SIGTERM."""
    current = asyncio.current_task()
    assert current is not None
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, current.cancel)
    plan = FaultPlan(latency_ms=a.latency, jitter_ms=a.latency * JITTER, loss=a.loss, seed=a.seed)
    bus = Bus(BusConfig(mode="client", connect=(a.connect,)), a.team, faults=plan).open()
    try:
        total = a.claims + WARMUP
        peers = PeerProtocol(a.name, TaskTree.from_spec(task(total)), {"r0", "r1"}, bus)
        peers.connect()
        await peers.join()
        await asyncio.sleep(0.3)
        if a.name != "r0":
            try:
                await asyncio.sleep(3600)
            finally:
                c = bus.faults.counts
                print(json.dumps({"sent": c.sent, "dropped": c.lost}), flush=True)
        times: list[float] = []
        lost = 0
        for i in range(total):
            node = f"PLACE-o{i}"
            t0 = time.perf_counter()
            won = await peers.claim(node)
            if i >= WARMUP:
                times.append(time.perf_counter() - t0)
            if won:
                peers.finish(node, True)
            else:
                lost += 1
        c = bus.faults.counts
        print(json.dumps({"claim": times, "lost": lost, "sent": c.sent, "dropped": c.lost}), flush=True)
    except asyncio.CancelledError:
        pass
    finally:
        bus.close()


def cell(endpoint: str, team: str, latency: float, loss: float, claims: int) -> dict:
    procs: list[subprocess.Popen] = []
    try:
        for i, name in enumerate(("r0", "r1")):
            procs.append(subprocess.Popen(
                [sys.executable, __file__, "--role", "teammate", "--name", name, "--team", team, "--connect", endpoint,
                 "--latency", str(latency), "--loss", str(loss), "--claims", str(claims), "--seed", str(17 + i)],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            ))
        out, _ = procs[0].communicate(timeout=300)
        result = json.loads(out.strip().splitlines()[-1])
        procs[1].terminate()
        other, _ = procs[1].communicate(timeout=10)
        lines = other.strip().splitlines()
        if lines:
            answerer = json.loads(lines[-1])
            result["sent"] += answerer["sent"]
            result["dropped"] += answerer["dropped"]
        return result
    finally:
        end_processes(procs)


async def part_a(claims: int, latencies: tuple[float, ...], losses: tuple[float, ...]) -> None:
    endpoint = loopback_endpoint()
    router = Bus(BusConfig(mode="router", listen=(endpoint,)), "benchfaults").open()
    loop = asyncio.get_running_loop()
    t_start = time.monotonic()
    try:
        print(f"(a) claim resolution, 2 teammate processes via one router on loopback, default PeerTiming "
              f"(resend 0.2 s); jitter {JITTER:.0%} of latency; ms from publish to decision")
        print("    lost: claims lost; dropped/sent: messages the fault layer dropped of all the two processes "
              "published; median/2L: the median over twice the injected latency")
        print(f"{'latency':>8} {'loss':>6} {'claims':>6} {'median':>8} {'p95':>8} {'max':>8} {'lost':>5} "
              f"{'dropped/sent':>13} {'median/2L':>10}")
        for lat in latencies:
            for loss in losses:
                n = claims_for(lat, claims)
                team = f"bf{int(lat)}x{int(loss * 1000)}x{int(time.time() * 1000) % 100000}"
                r = await loop.run_in_executor(None, cell, endpoint, team, lat, loss, n)
                ms = [x * 1000 for x in r["claim"]]
                med = statistics.median(ms)
                ratio = f"{med / (2 * lat):10.2f}" if lat else f"{'-':>10}"
                print(f"{lat:6.0f}ms {loss:6.0%} {len(ms):6d} {med:8.2f} {pct(ms, 0.95):8.2f} {max(ms):8.2f} "
                      f"{r['lost']:5d} {r['dropped']:6d}/{r['sent']:<6d} {ratio}", flush=True)
    finally:
        router.close()
    print(f"(a) took {time.monotonic() - t_start:.0f} s")


def team_run(latency: float, loss: float, seed: int, out: Path) -> dict:
    team = f"bfrun{int(time.time() * 1000) % 10**8}"
    cmd = [sys.executable, "-m", "cli", "run", str(SCENARIO), "--speed", "10", "--latency", str(latency),
           "--jitter", str(latency * JITTER), "--loss", str(loss), "--out", str(out), "-q", "--team", team,
           "--seed", str(seed), "--timeout", "240"]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    wall = time.monotonic() - t0
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {"success": False, "ended": f"no summary.json (exit {proc.returncode})"}
    return {**summary, **task_span(out / "events.jsonl"), "bench_wall_s": wall}


def task_span(events: Path) -> dict:
    """From the first claim won to the last placement, simulated and wall: the makespans in ``summary.json``
    count from the launch, so they also carry however long the processes took to start on a loaded machine."""
    try:
        evs = [json.loads(line) for line in events.read_text().splitlines() if line.strip()]
    except (OSError, ValueError):
        return {}
    first = [e for e in evs if e.get("state") == "working"]
    last = [e for e in evs if e.get("state") == "done" and e.get("by") == e.get("agent")]
    if not first or not last:
        return {}
    return {"task_sim_s": max(e["sim_time"] for e in last) - min(e["sim_time"] for e in first),
            "task_wall_s": max(e["t"] for e in last) - min(e["t"] for e in first)}


def med(xs: list[float]) -> str:
    return f"{statistics.median(xs):.1f}" if xs else "-"


def part_b(configs: list[tuple[float, float]], runs: int) -> None:
    t_start = time.monotonic()
    print(f"(b) task makespan, `hrteam run {SCENARIO.name} --speed 10`, {runs} run(s) per configuration; "
          f"faults on all team traffic")
    print("    configurations: " + ", ".join(f"{lat:g} ms/{loss:.0%}" for lat, loss in configs))
    print("    makespan: summary.json's (from the launch); task: from the first claim won to the last placement; "
          "sim/wall: the speed the world kept up during the task")
    print(f"{'latency':>8} {'loss':>6} {'ok':>5} {'makespan sim s':>15} {'makespan wall s':>16} {'task sim s':>11} "
          f"{'task wall s':>12} {'sim/wall':>9} {'claims lost':>12} {'run wall s':>11}")
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        for lat, loss in configs:
            results = [team_run(lat, loss, seed, Path(tmp) / f"l{lat:g}-p{loss:g}-s{seed}") for seed in range(runs)]
            ok = [r for r in results if r.get("success")]
            sim = [r["makespan_sim_s"] for r in ok if r.get("makespan_sim_s") is not None]
            wall = [r["makespan_s"] for r in ok if r.get("makespan_s") is not None]
            task_sim = [r["task_sim_s"] for r in ok if "task_sim_s" in r]
            task_wall = [r["task_wall_s"] for r in ok if "task_wall_s" in r]
            conflicts = [r.get("conflicts", 0) for r in results]
            print(f"{lat:6.0f}ms {loss:6.0%} {len(ok):>2}/{len(results):<2} {med(sim):>15} {med(wall):>16} "
                  f"{med(task_sim):>11} {med(task_wall):>12} "
                  f"{med([a / b for a, b in zip(task_sim, task_wall, strict=False)]):>9} {med(conflicts):>12} "
                  f"{med([r['bench_wall_s'] for r in results]):>11}", flush=True)
            for r in results:
                if not r.get("success"):
                    print(f"    failed run: {r.get('ended')}")
    print(f"(b) took {time.monotonic() - t_start:.0f} s")


def main(a: argparse.Namespace) -> None:
    if a.quick:
        cross = [(0.0, 0.0), (50.0, 0.05), (200.0, 0.2)]
    elif a.grid:
        cross = [(lat, loss) for lat in LATENCIES_MS for loss in LOSSES]
    else:
        cross = [(0.0, 0.0), (50.0, 0.0), (200.0, 0.0), (50.0, 0.01), (50.0, 0.05), (50.0, 0.2)]
    if a.part in ("a", "both"):
        asyncio.run(part_a(a.claims, LATENCIES_MS, LOSSES))
    if a.part in ("b", "both"):
        part_b(cross, a.runs)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("a", "b", "both"), default="both")
    ap.add_argument("--claims", type=int, default=40, help="claims per cell in (a); fewer at 200 ms")
    ap.add_argument("--runs", type=int, default=1, help="team runs per configuration in (b)")
    ap.add_argument("--quick", action="store_true", help="(b): only the diagonal 0 ms/0 %%, 50 ms/5 %%, 200 ms/20 %%")
    ap.add_argument("--grid", action="store_true", help="(b): every latency with every loss, 16 configurations")
    ap.add_argument("--role", default="main")
    ap.add_argument("--name")
    ap.add_argument("--team")
    ap.add_argument("--connect")
    ap.add_argument("--latency", type=float, default=0.0)
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.role == "teammate":
        asyncio.run(teammate(args))
    else:
        main(args)
