"""Claim resolution time between 2 and 8 teammate processes on loopback, against the bare Zenoh round trip.

Each teammate is its own OS process running the real PeerProtocol on a generated AND task; one of them
claims behaviors one after another and times each claim from publish to decision. The same processes also
echo pings, so the bare round trip (to one peer, and to all peers) is measured between the very same
processes. Prints medians and p99s; asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.peer import PeerProtocol, PeerTiming  # noqa: E402
from agents.tree import TaskTree  # noqa: E402
from bus.config import BusConfig, loopback_endpoint  # noqa: E402
from bus.messages import Claim  # noqa: E402
from bus.session import Bus  # noqa: E402
from scenarios.schema import TaskNode  # noqa: E402

CLAIMS = 300


def task(n: int) -> TaskNode:
    return TaskNode(type="AND", name="root", children=[TaskNode(type="PLACE", object=f"o{i}") for i in range(n)])


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


async def teammate(a: argparse.Namespace) -> None:
    bus = Bus(BusConfig(mode="client", connect=(a.connect,)), a.team).open()
    try:
        names = [f"r{i}" for i in range(a.n)]
        tree = TaskTree.from_spec(task(CLAIMS))
        peers = PeerProtocol(a.name, tree, set(names), bus, PeerTiming(resend=0.5, full_status=3600))
        peers.connect()
        ping_key, pong_key = f"hrteam/{a.team}/bench/ping", f"hrteam/{a.team}/bench/pong"
        pongs: dict[int, set[str]] = {}
        got = asyncio.Event()

        def on_ping(m: Claim, _k: str) -> None:
            bus.publish(pong_key, Claim(agent=a.name, node=m.node, clock=m.clock))

        def on_pong(m: Claim, _k: str) -> None:
            pongs.setdefault(m.clock, set()).add(m.agent)
            got.set()

        bus.subscribe(ping_key, Claim, on_ping)
        bus.subscribe(pong_key, Claim, on_pong)
        await peers.join()
        await asyncio.sleep(0.5)
        if a.name != "r0":
            await asyncio.sleep(a.hold)
            return
        others = set(names) - {a.name}
        rtt_one, rtt_all, claim = [], [], []
        for i in range(CLAIMS):
            t0 = time.perf_counter()
            bus.publish(ping_key, Claim(agent=a.name, node="x", clock=i))
            first = None
            while pongs.get(i, set()) < others:
                got.clear()
                await got.wait()
                if first is None and pongs.get(i):
                    first = time.perf_counter() - t0
            rtt_all.append(time.perf_counter() - t0)
            rtt_one.append(first if first is not None else rtt_all[-1])
            node = f"PLACE-o{i}"
            t0 = time.perf_counter()
            won = await peers.claim(node)
            claim.append(time.perf_counter() - t0)
            assert won
            peers.finish(node, True)
        print(json.dumps({"rtt_one": rtt_one, "rtt_all": rtt_all, "claim": claim}), flush=True)
    finally:
        bus.close()


def measure(n: int) -> dict:
    endpoint = loopback_endpoint()
    team = f"bench{n}"

    async def host() -> dict:
        router = Bus(BusConfig(mode="router", listen=(endpoint,)), team).open()
        procs = [
            subprocess.Popen(
                [sys.executable, __file__, "--role", "teammate", "--name", f"r{i}", "--n", str(n), "--team", team,
                 "--connect", endpoint, "--hold", "60"],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            )
            for i in range(n)
        ]
        try:
            loop = asyncio.get_running_loop()
            out, _ = await loop.run_in_executor(None, lambda: procs[0].communicate(timeout=300))
            return json.loads(out.strip().splitlines()[-1])
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait(10)
            router.close()

    return asyncio.run(host())


def main() -> None:
    print(f"claim resolution on loopback, {CLAIMS} sequential claims, via one router (ms)")
    print(f"{'robots':>6} {'rtt1 med':>9} {'rtt1 p99':>9} {'rttN med':>9} {'rttN p99':>9} {'claim med':>10} "
          f"{'claim p99':>10} {'p99 ratio':>10}")
    for n in (2, 8):
        r = measure(n)
        ms = {k: [x * 1000 for x in v] for k, v in r.items()}
        ratio = pct(ms["claim"], 0.99) / pct(ms["rtt_all"], 0.99)
        print(
            f"{n:>6} {statistics.median(ms['rtt_one']):9.3f} {pct(ms['rtt_one'], .99):9.3f} "
            f"{statistics.median(ms['rtt_all']):9.3f} {pct(ms['rtt_all'], .99):9.3f} "
            f"{statistics.median(ms['claim']):10.3f} {pct(ms['claim'], .99):10.3f} {ratio:10.2f}"
        )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", default="main")
    ap.add_argument("--name")
    ap.add_argument("--n", type=int)
    ap.add_argument("--team")
    ap.add_argument("--connect")
    ap.add_argument("--hold", type=float, default=60)
    args = ap.parse_args()
    if args.role == "teammate":
        asyncio.run(teammate(args))
    else:
        main()
