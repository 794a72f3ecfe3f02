"""A protocol-test teammate: one OS process that runs the real PeerProtocol and claims a node at a set instant.

Prints one JSON line: whether it won, when it claimed and decided. Used by tests/test_claim_protocol.py.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.peer import PeerProtocol, PeerTiming  # noqa: E402
from agents.tree import TaskTree  # noqa: E402
from bus.config import BusConfig  # noqa: E402
from bus.faults import FaultPlan  # noqa: E402
from bus.session import Bus  # noqa: E402
from scenarios.schema import SHIPPED, load_scenario  # noqa: E402


async def main(a: argparse.Namespace) -> dict:
    scenario = load_scenario(SHIPPED / "multi-robot-1.yaml")
    faults = FaultPlan(latency_ms=a.latency, loss=a.loss, dup=a.dup, keys=tuple(a.fault_keys), seed=a.seed)
    bus = Bus(BusConfig(mode="client", connect=(a.connect,)), a.team, faults=faults).open()
    try:
        tree = TaskTree.from_spec(scenario.task)
        peers = PeerProtocol(a.name, tree, set(a.team_members), bus, PeerTiming(resend=0.1, join_wait=20))
        peers.connect()
        await peers.join()
        for prereq in a.done:
            tree.set_done(prereq, "setup")
        await asyncio.sleep(max(0.0, a.at - time.time()))
        t_claim = time.time()
        won = await peers.claim(a.node)
        t_decided = time.time()
        if won:
            await asyncio.sleep(a.hold)
            peers.finish(a.node, True)
        await asyncio.sleep(max(0.0, a.until - time.time()))
        return {"name": a.name, "node": a.node, "won": won, "t_claim": t_claim, "t_decided": t_decided,
                "working_by": tree.behaviors[a.node].working_by, "done_by": tree.behaviors[a.node].done_by,
                "lost": peers.claims_lost, "dropped": bus.dropped, "injected_lost": bus.faults.counts.lost}
    finally:
        bus.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--name", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--team-members", nargs="+", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--node", required=True)
    p.add_argument("--done", nargs="*", default=[])
    p.add_argument("--at", type=float, required=True)
    p.add_argument("--until", type=float, required=True)
    p.add_argument("--hold", type=float, default=0.5)
    p.add_argument("--latency", type=float, default=0.0)
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--dup", type=float, default=0.0)
    p.add_argument("--fault-keys", nargs="*", default=["hrteam/**"])
    p.add_argument("--seed", type=int, default=0)
    print(json.dumps(asyncio.run(main(p.parse_args()))), flush=True)
