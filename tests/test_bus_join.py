"""Joining the bus: processes of a standalone team start in any order (a client waits for its router), and one
whose router never comes ends with one line and its own exit code instead of a traceback."""

from __future__ import annotations

import asyncio
import sys
import uuid

import pytest

from bus.config import CONNECT_WAIT_WALL_S, BusConfig, free_port, loopback_endpoint
from bus.lifecycle import EXIT_NO_BUS, WORLD, Shell
from bus.session import Bus
from tests.conftest import Procs


@pytest.mark.timeout(60)
async def test_a_world_started_before_its_router_joins_once_the_router_listens(procs: Procs) -> None:
    team = "join" + uuid.uuid4().hex[:8]
    hub = loopback_endpoint()
    cli = [sys.executable, "-m", "cli"]
    world = procs.start([*cli, "world", "human-robot", "--team", team, "--connect", hub, "--speed", "1"])
    await asyncio.sleep(2.0)
    assert world.poll() is None, world.communicate()
    procs.start([*cli, "router", "--listen", hub, "--team", team])
    probe = Bus(BusConfig(connect=(hub,)), team).open()
    try:
        for _ in range(int(CONNECT_WAIT_WALL_S * 5)):
            alive = probe.alive_now() or set()
            if WORLD in alive:
                break
            await asyncio.sleep(0.2)
        assert WORLD in alive, alive
        assert world.poll() is None
    finally:
        probe.close()


@pytest.mark.timeout(30)
async def test_a_client_whose_router_never_listens_ends_with_one_line(capsys) -> None:
    dead = loopback_endpoint(free_port())
    config = BusConfig(mode="client", connect=(dead,), extra={"connect/timeout_ms": 300})
    ran: list[str] = []

    async def start(_shell: Shell) -> int:
        ran.append("work")
        return 0

    code = await Shell(config, "t", "pr2", watch_world=True).run(start)
    err = capsys.readouterr().err
    assert code == EXIT_NO_BUS
    assert ran == []
    assert err.count("\n") == 1 and err.startswith(f"pr2: cannot join the bus at {dead} ("), err
    assert "Traceback" not in err
