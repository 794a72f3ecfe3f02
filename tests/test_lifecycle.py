"""The world-death watch: a teammate stops when the world's liveliness token stays gone, and only then."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import pytest

from bus.lifecycle import EXIT_WORLD_GONE, WORLD, unless_world_gone

pytestmark = pytest.mark.timeout(30)


class Liveliness:
    """Tokens as a router knows them; ``notify`` False drops every change notice (the lookup still sees them)."""

    def __init__(self, notify: bool = True) -> None:
        self.tokens: set[str] = set()
        self.notify = notify
        self.watchers: list[Callable[[str, bool], None]] = []

    def watch_alive(self, callback: Callable[[str, bool], None]) -> None:
        self.watchers.append(callback)
        for agent in self.tokens:
            callback(agent, True)

    def alive_now(self, timeout: float = 1.0) -> set[str] | None:
        return set(self.tokens) | {"me"}

    def set(self, agent: str, alive: bool) -> None:
        (self.tokens.add if alive else self.tokens.discard)(agent)
        if self.notify:
            for cb in self.watchers:
                cb(agent, alive)


async def _forever() -> int:
    await asyncio.sleep(3600)
    return 0


@pytest.mark.parametrize("notify", [True, False], ids=["notice delivered", "notice lost"])
async def test_world_gone_for_the_grace_stops_the_work(notify: bool, capsys) -> None:
    live = Liveliness(notify)
    live.set(WORLD, True)
    watch = asyncio.ensure_future(unless_world_gone(live, _forever(), "pr2", grace=0.3, poll=0.05))
    await asyncio.sleep(0.2)
    assert not watch.done()
    live.set(WORLD, False)
    assert await asyncio.wait_for(watch, 3) == EXIT_WORLD_GONE
    assert "pr2: the world server is gone" in capsys.readouterr().out


async def test_a_world_back_within_the_grace_and_a_never_seen_world_stop_nothing() -> None:
    live = Liveliness()
    live.set(WORLD, True)
    watch = asyncio.ensure_future(unless_world_gone(live, _forever(), "pr2", grace=0.4, poll=0.05))
    live.set(WORLD, False)
    await asyncio.sleep(0.2)
    live.set(WORLD, True)
    await asyncio.sleep(0.5)
    assert not watch.done()
    watch.cancel()
    unseen = asyncio.ensure_future(unless_world_gone(Liveliness(), _forever(), "pr2", grace=0.1, poll=0.05))
    await asyncio.sleep(0.4)
    assert not unseen.done()
    unseen.cancel()
    await asyncio.gather(watch, unseen, return_exceptions=True)


async def test_the_work_ending_first_gives_its_own_exit_code() -> None:
    live = Liveliness()
    live.set(WORLD, True)

    async def work() -> int:
        await asyncio.sleep(0.05)
        return 7

    assert await unless_world_gone(live, work(), "pr2", grace=0.3, poll=0.05) == 7


async def test_the_shell_runs_the_work_then_its_teardowns_newest_first_then_closes_the_bus() -> None:
    from bus.config import BusConfig
    from bus.lifecycle import Shell

    shell = Shell(BusConfig(), "shelltest", "pr2", alive=True)
    said: list[str] = []

    async def drained() -> None:
        await asyncio.sleep(0.01)
        said.append("drained" if shell.bus._session is not None else "drained after close")

    async def start(s: Shell) -> int:
        s.on_close(lambda: said.append("first registered"))
        s.on_close(drained)
        assert "pr2" in (s.bus.alive_now(1.0) or set())
        return 7

    assert await shell.run(start) == 7
    assert said == ["drained", "first registered"]
    assert shell.bus._session is None


async def test_the_shell_ends_a_cancelled_process_with_0_and_a_failed_one_with_its_error() -> None:
    from bus.config import BusConfig
    from bus.lifecycle import Shell

    closed: list[str] = []

    async def forever(s: Shell) -> int:
        s.on_close(lambda: closed.append("forever"))
        return await _forever()

    async def broken(s: Shell) -> int:
        s.on_close(lambda: closed.append("broken"))
        raise ValueError("no such robot")

    running = asyncio.ensure_future(Shell(BusConfig(), "shelltest", "a").run(forever))
    await asyncio.sleep(0.3)
    running.cancel()
    assert await running == 0
    failing = Shell(BusConfig(), "shelltest", "b")
    with pytest.raises(ValueError, match="no such robot"):
        await failing.run(broken)
    assert closed == ["forever", "broken"] and failing.bus._session is None
