"""A standalone team (one process per command, joined through a router) whose world server is killed mid-task:
every robot, person and grasp module ends by itself, soon, with a clear message, instead of stalling."""

from __future__ import annotations

import asyncio
import signal
import sys
import time
import uuid
from pathlib import Path

import pytest

from bus.config import BusConfig, loopback_endpoint
from bus.lifecycle import EXIT_WORLD_GONE, WORLD_GRACE_WALL_S
from bus.messages import PeerStatus
from bus.session import Bus
from tests.conftest import Procs, processes_with

SCENARIO = "human-robot"


@pytest.mark.timeout(150)
async def test_teammates_end_cleanly_when_the_world_server_dies(procs: Procs, tmp_path: Path) -> None:
    team = "gone" + uuid.uuid4().hex[:8]
    hub = loopback_endpoint()
    net = ["--team", team, "--connect", hub]
    cli = [sys.executable, "-m", "cli"]

    def start(name: str, *args: str):
        log = (tmp_path / f"{name}.out").open("w")
        return procs.start([*cli, *args], stdout=log, stderr=log)

    start("router", "router", "--listen", hub, "--team", team)
    world = start("world", "world", SCENARIO, *net, "--speed", "3")
    members = {name: start(name, *args) for name, args in {
        "pr2": ("robot", "pr2", SCENARIO, *net), "baxter": ("robot", "baxter", SCENARIO, *net),
        "grasp-pr2": ("grasp", "pr2", SCENARIO, *net), "grasp-baxter": ("grasp", "baxter", SCENARIO, *net),
        "human": ("human", "human", SCENARIO, *net),
    }.items()}

    working = asyncio.Event()

    def on_status(msg: PeerStatus, _key: str) -> None:
        if any(n.state == "working" for n in msg.nodes):
            working.set()

    probe = Bus(BusConfig(connect=(hub,)), team).open()
    try:
        probe.subscribe(probe.keys.statuses(), PeerStatus, on_status)
        await asyncio.wait_for(working.wait(), 90)
    finally:
        probe.close()
    assert all(p.poll() is None for p in members.values()), "a teammate ended before the world went"

    world.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    codes: dict[str, int] = {}
    while len(codes) < len(members) and time.monotonic() - killed < 30:
        codes.update({n: p.returncode for n, p in members.items() if n not in codes and p.poll() is not None})
        await asyncio.sleep(0.2)
    took = time.monotonic() - killed
    outs = {n: (tmp_path / f"{n}.out").read_text() for n in members}
    wrong = {n: outs[n][-3000:] for n in members if codes.get(n) != EXIT_WORLD_GONE}
    assert not wrong, (codes, wrong)
    assert took < WORLD_GRACE_WALL_S + 10, took
    for name, out in outs.items():
        assert f"{name}: the world server is gone" in out, out[-1500:]
        assert "Traceback" not in out, out[-3000:]
    procs.stop_all()
    assert processes_with(team) == []
