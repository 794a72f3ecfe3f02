"""Hostile input during a real run: garbage, oversized, out-of-schema and replayed messages on every key expression.

``hrteam run`` hosts the team's router on a known port; an intruder session (no liveliness token, so no teammate)
records every sample the team sends and, all through the run, puts on each key it has seen and on every key the
layout defines: random bytes, a payload over the size limit, JSON of the wrong shape, and a verbatim replay of a
sample from a second or more before. No teammate may crash, nothing done may be undone, the invariants must hold.
"""

from __future__ import annotations

import asyncio
import json
import random
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from agents.invariants import check
from bus.config import BusConfig, free_port
from bus.session import MAX_PAYLOAD, Bus
from scenarios.schema import load_scenario
from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent
SMALL = Path(__file__).resolve().parent / "scenarios" / "two-robots-small.yaml"


def layout_keys(bus: Bus, robots: list[str]) -> list[str]:
    """One concrete key for every key expression of the layout (per robot where it is per robot)."""
    k = bus.keys
    keys = [k.world_state(), k.questions().replace("*", "human"), k.answers().replace("*", "pr2")]
    for r in robots:
        keys += [k.world_command(r), k.world_reply(r), k.world_stop(r), k.camera(r), k.grasp_scores(r), k.status(r),
                 k.claim(r), k.event(r), k.intent(r), k.answer(r)]
        keys += [k.claim_replies_to(r).replace("*", other) for other in robots if other != r]
    return keys


async def intrude(bus: Bus, robots: list[str], run: subprocess.Popen, seed: int) -> dict[str, int]:
    """Until the run ends: every 40 ms one hostile message on each known key; returns counts by kind."""
    rng = random.Random(seed)
    seen: dict[str, list[tuple[float, bytes]]] = {}

    def on_sample(sample) -> None:  # zenoh callback thread: just keep the bytes
        seen.setdefault(str(sample.key_expr), []).append((time.monotonic(), sample.payload.to_bytes()))

    sub = bus.session.declare_subscriber(f"{bus.keys.prefix}/**", on_sample)
    counts = {"garbage": 0, "oversized": 0, "out-of-schema": 0, "replayed": 0}
    oversized = b"{" + b" " * (MAX_PAYLOAD + 1) + b"}"
    try:
        while run.poll() is None:
            now = time.monotonic()
            for key in sorted(set(layout_keys(bus, robots)) | set(seen)):
                kind = rng.choice(list(counts))
                if kind == "garbage":
                    payload = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
                elif kind == "oversized":
                    if rng.random() > 0.05:
                        continue
                    payload = oversized
                elif kind == "out-of-schema":
                    payload = json.dumps(rng.choice([
                        {"agent": 7, "node": None}, [1, 2, 3], {"seq": -1, "sim_time": "soon"},
                        {"agent": "pr2", "node": "PLACE-cup", "state": "done", "clock": 10**30},
                    ])).encode()
                else:
                    old = [p for t, p in seen.get(key, ()) if now - t > 1.0]
                    if not old:
                        continue
                    payload = rng.choice(old)
                bus.put(key, payload)
                counts[kind] += 1
            await asyncio.sleep(0.04)
    finally:
        sub.undeclare()
    return counts


@pytest.mark.timeout(240)
async def test_team_completes_under_garbage_oversized_out_of_schema_and_replayed_messages(tmp_path: Path) -> None:
    team = "hostile" + uuid.uuid4().hex[:8]
    port = free_port()
    out = tmp_path / "run"
    log = (tmp_path / "launcher.log").open("w")
    run = subprocess.Popen(
        [sys.executable, "-m", "cli", "run", "--no-record", str(SMALL), "--speed", "10", "--port", str(port),
         "--team", team,
         "--out", str(out), "--timeout", "180", "-q", "--seed", "4"],
        cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, text=True,
    )
    bus = None
    robots = [t.name for t in load_scenario(SMALL).teammates]
    try:
        deadline = time.monotonic() + 60
        while bus is None:  # the launcher's router comes up a moment after the process starts
            try:
                bus = Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)), team).open()
            except zenoh.ZError:
                assert run.poll() is None and time.monotonic() < deadline, "the launcher's router never came up"
                await asyncio.sleep(0.2)
        counts = await intrude(bus, robots, run, seed=4)
    finally:
        if bus is not None:
            bus.close()
        if run.poll() is None:
            run.terminate()
        run.wait(60)
        log.close()
    text = (tmp_path / "launcher.log").read_text()
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert all(counts[k] > 0 for k in ("garbage", "out-of-schema", "replayed")), counts
    assert run.returncode == 0 and summary["success"], (summary, text[-2000:])
    assert check(load_scenario(SMALL).task, events) == []
    last: dict[tuple[str, str], str] = {}
    for e in sorted((e for e in events if "state" in e and "/" not in e["agent"]), key=lambda e: e["t"]):
        assert last.get((e["agent"], e["node"])) != "done", f"undone after done: {e}"  # nothing done is lost
        last[(e["agent"], e["node"])] = e["state"]
    for robot in robots:
        assert all(last.get((robot, node)) == "done" for node in summary["allocation"]), (robot, last)
    logs = "".join(p.read_text(errors="replace") for p in out.glob("*.log"))
    assert "Traceback" not in logs, "a teammate raised"
    assert "dropped malformed" in logs and "dropped oversized" in logs, "the garbage never reached a teammate"
    assert processes_with(team) == []
