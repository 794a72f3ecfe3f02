"""The claim protocol between real OS processes over Zenoh on loopback: simultaneous claims, late and lost replies."""

from __future__ import annotations

import json
import time
import uuid

import pytest

pytestmark = [pytest.mark.timeout(90)]


def _contend(procs, endpoint: str, plan: dict[str, dict], start_in: float = 3.0, total: float = 3.0) -> list[dict]:
    team = "t" + uuid.uuid4().hex[:8]
    at = time.time() + start_in
    names = list(plan)
    ps = []
    for name, opts in plan.items():
        args = ["tests/peer_contender.py", "--name", name, "--team", team, "--team-members", *names,
                "--connect", endpoint, "--at", str(at), "--until", str(at + total)]
        for k, v in opts.items():
            args += [f"--{k}", *(v if isinstance(v, list) else [str(v)])]
        ps.append(procs.python(*args))
    out = []
    for p in ps:
        stdout, stderr = p.communicate(timeout=60)
        assert p.returncode == 0, stderr
        out.append(json.loads(stdout.strip().splitlines()[-1]))
    return out


async def _run(procs, endpoint, plan, **kw):
    import asyncio

    return await asyncio.get_running_loop().run_in_executor(None, lambda: _contend(procs, endpoint, plan, **kw))


@pytest.mark.parametrize("n", [2, 3])
async def test_simultaneous_claims_exactly_one_works(router, router_endpoint, procs, n: int) -> None:
    plan = {f"r{i}": {"node": "PLACE-cup"} for i in range(n)}
    results = await _run(procs, router_endpoint, plan)
    winners = [r for r in results if r["won"]]
    assert len(winners) == 1, results
    for r in results:
        assert r["done_by"] == winners[0]["name"], results
    assert sum(r["lost"] for r in results) == n - 1


async def test_or_alternatives_claimed_at_once_exactly_one_starts(router, router_endpoint, procs) -> None:
    done = ["PLACE-sandwich"]
    plan = {"a": {"node": "PLACE-orange", "done": done}, "b": {"node": "PLACE-apple", "done": done}}
    results = await _run(procs, router_endpoint, plan)
    assert [r["won"] for r in results].count(True) == 1, results


async def test_delayed_replies_still_exactly_one(router, router_endpoint, procs) -> None:
    slow = {"latency": 350, "fault-keys": ["hrteam/*/peer/reply/**"], "dup": 0.5}
    plan = {"a": {"node": "PLACE-cup", **slow}, "b": {"node": "PLACE-cup", **slow, "seed": 2}}
    results = await _run(procs, router_endpoint, plan, total=4.0)
    assert [r["won"] for r in results].count(True) == 1, results
    winner = next(r for r in results if r["won"])
    assert winner["t_decided"] - winner["t_claim"] >= 0.3, results  # it did wait for the late reply


async def test_dropped_replies_resent_still_exactly_one(router, router_endpoint, procs) -> None:
    lossy = {"loss": 0.6, "fault-keys": ["hrteam/*/peer/reply/**", "hrteam/*/peer/claim/**"]}
    plan = {"a": {"node": "PLACE-cup", **lossy, "seed": 1}, "b": {"node": "PLACE-cup", **lossy, "seed": 7}}
    results = await _run(procs, router_endpoint, plan, total=4.0)
    assert [r["won"] for r in results].count(True) == 1, results
    assert sum(r["injected_lost"] for r in results) > 0, results
