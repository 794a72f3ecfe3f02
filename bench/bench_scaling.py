"""How the peer protocol scales with the team: 2 to 32 robot processes on one large generated task, no physics.

Every robot is its own OS process, a Zenoh client of one router on loopback (multicast scouting off, explicit
endpoints), running the real decision loop of ``RobotTeammate.run`` without a world: ``TaskTree.update`` with
seeded random potentials, ``PeerProtocol.claim``, a fixed short sleep standing in for the pick-and-place, then
``PeerProtocol.finish``, until its tree is complete. Prints makespan against the ideal, messages published per
decision, claims lost (and per behavior done) and CPU per teammate, and an ERROR line when any behavior was not
done exactly once by exactly one robot; asserts nothing. ``--work 1.0 --groups 2 --groups-16 2`` is the run
closer to a pick-and-place (1 s per behavior, 40 behaviors to do). The robots run niced (``--robot-nice``): the
router stands for the network, which in a real team does not share two cores with 32 robots.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import logging
import math
import os
import resource
import signal
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from agents.peer import PeerProtocol, PeerTiming  # noqa: E402
from agents.robot import RobotTiming  # noqa: E402
from agents.team import end_processes  # noqa: E402
from agents.tree import TaskTree  # noqa: E402
from bus.config import BusConfig, loopback_endpoint  # noqa: E402
from bus.session import Bus  # noqa: E402
from scenarios.schema import TaskNode  # noqa: E402

TEAMS = (2, 4, 8, 16, 32)
WORK_WALL_S = 0.02
LINGER_WALL_S = 0.5
TEAM_SLACK_WALL_S = 180.0  # beyond a robot's --timeout: the join wait, startup and the linger
KINDS = ("claim", "reply", "status", "event")
# The robots run niced so that the router, which stands for the network (in a real team it has its own machine),
# is not starved: at 0, 33 processes on 2 cores starve it past the 2 s lease and robots are taken for gone.
ROBOT_NICE = 10


def make_task(groups: int, width: int) -> TaskNode:
    """A THEN of ``groups`` AND groups of ``width`` members each, every fourth member an OR of two behaviors."""
    def member(g: int, m: int) -> TaskNode:
        if m % 4 == 3:
            return TaskNode(type="OR", name=f"g{g}-or{m}",
                            children=[TaskNode(type="PLACE", object=f"o{g}-{m}{s}") for s in "ab"])
        return TaskNode(type="PLACE", object=f"o{g}-{m}")

    return TaskNode(type="THEN", name="root", children=[
        TaskNode(type="AND", name=f"g{g}", children=[member(g, m) for m in range(width)]) for g in range(groups)
    ])


def cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


async def robot(a: argparse.Namespace) -> None:
    """One robot process: join, wait for the common start, run the decision loop to completion, print a JSON line."""
    loop = asyncio.get_running_loop()
    current = asyncio.current_task()
    assert current is not None
    loop.add_signal_handler(signal.SIGTERM, current.cancel)
    config = BusConfig(mode="client", connect=(a.connect,))
    if a.lease_ms:
        config = dataclasses.replace(config, lease_ms=a.lease_ms)
    bus = Bus(config, a.team).open()
    kinds: Counter[str] = Counter()
    put = bus.put

    def counting_put(key: str, payload: bytes, *, reliable: bool = True) -> None:
        parts = key.split("/")
        kinds[parts[3] if parts[2] == "peer" else parts[2]] += 1
        put(key, payload, reliable=reliable)

    bus.put = counting_put  # type: ignore[method-assign]  # counts this one bus's messages
    try:
        tree = TaskTree.from_spec(make_task(a.groups, a.width))
        timing = PeerTiming(full_status=a.full_status, join_wait=120)
        peers = PeerProtocol(a.name, tree, {f"r{i}" for i in range(a.n)}, bus, timing)
        peers.connect()
        rng = np.random.default_rng(1000 + a.index)
        potentials = dict(zip(tree.behaviors, rng.uniform(0.1, 1.0, len(tree.behaviors)).tolist(), strict=True))
        await peers.join()
        print("ready", flush=True)
        start = float(await loop.run_in_executor(None, sys.stdin.readline))
        await asyncio.sleep(max(0.0, start - time.time()))
        cycle = RobotTiming().cycle
        kinds.clear()
        cpu0, sent0 = cpu_s(), bus.faults.counts.sent
        performed: list[str] = []
        claims_won: list[float] = []
        claims_lost: list[float] = []
        t_last = time.time()
        deadline = time.monotonic() + a.timeout
        stuck: dict[str, list[str]] = {}
        while not tree.complete and time.monotonic() < deadline:
            choice = tree.update(potentials)
            peers.emit_changes()
            won = False
            if choice is not None:
                t_claim = time.perf_counter()
                try:
                    won = await asyncio.wait_for(peers.claim(choice), max(0.1, deadline - time.monotonic()))
                except TimeoutError:
                    stuck[choice] = sorted(peers.core.claims.missing(choice))
                    break
                (claims_won if won else claims_lost).append(time.perf_counter() - t_claim)
            if choice is not None and won:
                await asyncio.sleep(a.work)
                peers.finish(choice, True)
                performed.append(choice)
                t_last = time.time()
                continue
            peers.wake.clear()
            try:
                await asyncio.wait_for(peers.wake.wait(), cycle)
            except TimeoutError:
                pass
        t_complete = time.time()
        cpu_task, sent = cpu_s() - cpu0, bus.faults.counts.sent - sent0
        task_kinds = dict(kinds)
        await peers.leave(LINGER_WALL_S)
        print(json.dumps({
            "name": a.name, "complete": tree.complete, "performed": performed, "t_last": t_last,
            "t_complete": t_complete, "start": start, "cpu_task": cpu_task, "cpu_exit": cpu_s(), "sent": sent,
            "kinds": task_kinds, "lost": peers.claims_lost, "cycles": tree.cycle,
            "loss_reasons": dict(peers.core.loss_reasons),
            "claims_won": claims_won, "claims_lost": claims_lost,
            "done_by": {n: b.done_by for n, b in tree.behaviors.items() if b.done},
            "stuck": stuck, "heard_not_alive": sorted(peers.core.heard - peers.core.alive),
        }), flush=True)
    except asyncio.CancelledError:
        pass
    finally:
        bus.close()


def verify(groups: int, width: int, results: list[dict]) -> list[str]:
    """Every problem with the outcome: a behavior done twice, two alternatives of one OR done, the task not
    complete by what was performed, or a robot whose tree disagrees about who did what."""
    errors: list[str] = []
    performer: dict[str, str] = {}
    counts = Counter(b for r in results for b in r["performed"])
    for b, c in counts.items():
        if c > 1:
            errors.append(f"{b} performed {c} times, by {sorted(r['name'] for r in results if b in r['performed'])}")
    for r in results:
        for b in r["performed"]:
            performer.setdefault(b, r["name"])
    check = TaskTree.from_spec(make_task(groups, width))
    for b in performer:
        clash = set(check.conflicting(b)) & performer.keys()
        if clash:
            errors.append(f"{b} and its OR alternative(s) {sorted(clash)} were all performed")
    for b, who in performer.items():
        check.set_done(b, who)
    if not check.complete:
        errors.append(f"the behaviors performed ({len(performer)}) do not complete the task")
    for r in results:
        if r.get("stuck"):
            errors.append(f"{r['name']} waited until its timeout for answers to {r['stuck']} (heard from but never "
                          f"seen alive: {r.get('heard_not_alive')})")
        if not r["complete"]:
            errors.append(f"{r['name']} stopped with its tree incomplete")
        elif r["done_by"] != performer:
            wrong = sorted(b for b in performer.keys() | r["done_by"].keys() if r["done_by"].get(b) != performer.get(b))
            errors.append(f"{r['name']}'s tree disagrees on who did {len(wrong)} behaviors, e.g. {wrong[:3]}")
    return errors


def stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.stdin is not None and not p.stdin.closed:
            p.stdin.close()
    end_processes(procs, grace=10)


async def measure(
    endpoint: str, n: int, groups: int, width: int, work: float, full_status: float, lease_ms: int = 0,
    robot_nice: int = 0, logs: Path | None = None,
) -> tuple[list[dict], float, float]:
    """One team of ``n`` robot processes on one task; their JSON results, the router's CPU seconds, startup wall s."""
    team = f"bscale{n}x{int(time.time() * 1000) % 10**7}"
    loop = asyncio.get_running_loop()
    t0 = time.monotonic()
    procs: list[subprocess.Popen] = []
    try:
        for i in range(n):
            err = open(logs / f"{team}-r{i}.log", "w") if logs else None  # noqa: SIM115 - the child holds it
            procs.append(subprocess.Popen(
                [sys.executable, __file__, "--child", "--name", f"r{i}", "--index", str(i), "--n", str(n),
                 "--team", team, "--connect", endpoint, "--groups", str(groups), "--width", str(width),
                 "--work", str(work), "--full-status", str(full_status), "--lease-ms", str(lease_ms),
                 "--robot-nice", str(robot_nice), *(["--logs", str(logs)] if logs else [])],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, stderr=err or subprocess.DEVNULL,
            ))
            if err is not None:
                err.close()
        pipes = [(p.stdin, p.stdout) for p in procs]
        for p, (_, out) in zip(procs, pipes, strict=True):
            assert out is not None
            line = await loop.run_in_executor(None, out.readline)
            if line.strip() != "ready":
                raise RuntimeError(f"a robot process did not start (exit {p.poll()})")
        startup = time.monotonic() - t0
        cpu0 = cpu_s()
        start = time.time() + 0.3
        readers = []
        for into, out in pipes:
            assert into is not None and out is not None
            into.write(f"{start}\n")
            into.close()
            readers.append(loop.run_in_executor(None, out.read))
        outs = await asyncio.gather(*readers)
        router_cpu = cpu_s() - cpu0
        return [json.loads(out.strip().splitlines()[-1]) for out in outs], router_cpu, startup
    finally:
        stop(procs)


def ideal_makespan(groups: int, width: int, n: int, work: float) -> float:
    """The makespan with free, instant coordination: each AND group's members shared out evenly, groups in turn."""
    return groups * math.ceil(width / n) * work


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def summarize(n: int, groups: int, width: int, work: float, results: list[dict], router_cpu: float) -> dict:
    """One table row from a team's results."""
    start = results[0]["start"]
    decisions = sum(len(r["performed"]) + r["lost"] for r in results)
    won = [x * 1000 for r in results for x in r["claims_won"]]
    lost = [x * 1000 for r in results for x in r["claims_lost"]]
    makespan = max(r["t_last"] for r in results) - start
    return {
        "robots": n, "behaviors": len(TaskTree.from_spec(make_task(groups, width)).behaviors), "todo": groups * width,
        "makespan": makespan, "ideal": makespan / ideal_makespan(groups, width, n, work),
        "per_decision": statistics.median(r["sent"] / max(1, len(r["performed"]) + r["lost"]) for r in results),
        "by_kind": {k: sum(r["kinds"].get(k, 0) for r in results) / max(1, decisions) for k in KINDS},
        "lost": sum(r["lost"] for r in results),
        "lost_per_done": sum(r["lost"] for r in results) / max(1, sum(len(r["performed"]) for r in results)),
        "won_med": statistics.median(won) if won else float("nan"),
        "won_p95": pct(won, 0.95), "lost_med": statistics.median(lost) if lost else float("nan"),
        "cpu_task": statistics.median(r["cpu_task"] for r in results),
        "cpu_exit": statistics.median(r["cpu_exit"] for r in results), "router_cpu": router_cpu,
        "all_know": max(r["t_complete"] for r in results) - start,
        "cycles": statistics.median(r["cycles"] / max(1e-9, r["t_complete"] - start) for r in results),
    }


async def main(a: argparse.Namespace) -> None:
    t_start = time.monotonic()
    endpoint = loopback_endpoint()
    router_config = BusConfig(mode="router", listen=(endpoint,))
    if a.lease_ms:
        router_config = dataclasses.replace(router_config, lease_ms=a.lease_ms)
    router = Bus(router_config, "benchscaling").open()
    rows: list[dict] = []
    try:
        for n in a.teams:
            groups, width = (a.groups_16, a.width) if n >= 16 else (a.groups, a.width)
            try:
                results, router_cpu, startup = await asyncio.wait_for(
                    measure(endpoint, n, groups, width, a.work, a.full_status, a.lease_ms, a.robot_nice, a.logs),
                    a.timeout + TEAM_SLACK_WALL_S)
            except (TimeoutError, RuntimeError, ValueError, IndexError) as exc:
                print(f"ERROR ({n} robots): the team did not finish ({type(exc).__name__} {exc})", flush=True)
                continue
            errors = verify(groups, width, results)
            row = summarize(n, groups, width, a.work, results, router_cpu)
            rows.append(row)
            verdict = f"{len(errors)} ERRORS" if errors else "OK: each exactly once, by one robot, every tree agrees"
            print(f"{n} robots: {row['behaviors']} behaviors ({groups} AND groups of {width} in a THEN, every 4th "
                  f"member an OR of 2), team started in {startup:.1f} s; performed "
                  f"{sum(len(r['performed']) for r in results)}; {verdict}", flush=True)
            reasons = Counter[str]()
            for r in results:
                reasons.update(r.get("loss_reasons", {}))
            print(f"  claims lost, by reason: {dict(reasons.most_common())}", flush=True)
            for e in errors[:10]:
                print(f"ERROR ({n} robots): {e}", flush=True)
    finally:
        router.close()
    print()
    print(f"scaling: robot processes via one router on loopback, {a.work * 1000:.0f} ms per behavior, default "
          f"PeerTiming; makespan from the common start to the last finish (wall)")
    print(f"{'robots':>6} {'behav':>5} {'to do':>5} {'makespan s':>10} {'x ideal':>7} {'msgs/dec':>8} "
          + " ".join(f"{k[:6]:>6}" for k in KINDS)
          + f" {'lost':>5} {'/done':>5} {'won ms med':>10} {'won p95':>8} {'lost med':>8} {'cpu task':>8} "
          f"{'cpu exit':>8} "
          f"{'router':>6} {'all know':>8} {'cycles/s':>8}")
    for r in rows:
        print(f"{r['robots']:>6} {r['behaviors']:>5} {r['todo']:>5} {r['makespan']:10.2f} {r['ideal']:7.2f} "
              f"{r['per_decision']:8.1f} " + " ".join(f"{r['by_kind'][k]:6.1f}" for k in KINDS)
              + f" {r['lost']:>5} {r['lost_per_done']:5.2f} {r['won_med']:10.1f} {r['won_p95']:8.1f} "
              f"{r['lost_med']:8.1f} {r['cpu_task']:8.2f} "
              f"{r['cpu_exit']:8.2f} {r['router_cpu']:6.2f} {r['all_know']:8.2f} {r['cycles']:8.0f}")
    print(f"  to do: behaviors a complete run performs (one per OR); x ideal: makespan over groups x ceil(width / "
          f"robots) x {a.work * 1000:.0f} ms; msgs/dec: what one robot published from the start until its tree was "
          f"complete, per decision (behaviors it did + claims it lost), median over robots; the four kind columns: "
          f"the same, summed over the team, per decision; lost: claims lost, whole team; /done: per behavior done; "
          f"won/lost ms: claim "
          f"resolution times; cpu task/exit: CPU s per robot process (median) during the task and in all at exit; "
          f"router: the router's CPU s during the task; all know: s until the last robot's tree was complete; "
          f"cycles/s: update cycles per second per robot (median)")
    print(f"took {time.monotonic() - t_start:.0f} s")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--teams", type=int, nargs="+", default=list(TEAMS))
    ap.add_argument("--groups", type=int, default=10, help="AND groups in the task's THEN")
    ap.add_argument("--groups-16", type=int, default=10, help="AND groups for teams of 16 and more")
    ap.add_argument("--width", type=int, default=20, help="members per AND group (every fourth an OR of two)")
    ap.add_argument("--work", type=float, default=WORK_WALL_S, help="seconds one behavior takes")
    ap.add_argument("--full-status", type=float, default=PeerTiming().full_status,
                    help="seconds between full status heartbeats (default: the protocol's)")
    ap.add_argument("--lease-ms", type=int, default=0,
                    help="the robots' Zenoh lease (default: BusConfig's); a starved process outliving it is taken "
                         "for gone, and the claim rule then trades exclusion for progress")
    ap.add_argument("--robot-nice", type=int, default=ROBOT_NICE,
                    help="niceness of the robot processes (default %(default)s: the router, standing for the "
                         "network, is not starved by 32 robots on two cores; 0: share the cores alike)")
    ap.add_argument("--logs", type=Path, help="a folder for each robot's warnings (who was taken for gone)")
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--name")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--n", type=int)
    ap.add_argument("--team")
    ap.add_argument("--connect")
    ap.add_argument("--timeout", type=float, default=180.0)
    args = ap.parse_args()
    if args.child:
        os.nice(args.robot_nice)
        if args.logs:
            logging.basicConfig(level=logging.WARNING, format="%(relativeCreated)d %(name)s %(message)s")
        asyncio.run(robot(args))
    else:
        asyncio.run(main(args))
