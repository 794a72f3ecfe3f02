"""The process shell every teammate process runs in: open the bus, announce liveliness, watch the world, run,
always close. SIGTERM and SIGINT end the process's coroutine so its bus session closes (Zenoh hangs otherwise)."""

from __future__ import annotations

import asyncio
import ctypes
import inspect
import os
import signal
import sys
from collections.abc import Awaitable, Callable
from contextlib import AsyncExitStack
from typing import TYPE_CHECKING, Protocol

from bus.recording import Recording

if TYPE_CHECKING:
    from bus.config import BusConfig
    from bus.faults import FaultPlan

SIGNALS = (signal.SIGTERM, signal.SIGINT)
LAUNCHER_ENV = "HRTEAM_LAUNCHER_PID"  # set by the launcher for its children: its own pid
PR_SET_PDEATHSIG = 1


def end_with_launcher() -> None:
    """In a process the launcher started (``LAUNCHER_ENV`` set): have the kernel send SIGTERM when the launcher
    dies, however it dies (kill -9 included), and end at once if it died before that was arranged. The child does
    this itself because the launcher, which runs Zenoh's threads, must not run Python between fork and exec."""
    launcher = os.environ.pop(LAUNCHER_ENV, None)
    if launcher is None:
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return  # not Linux: the launcher still ends its children on every exit it lives through
    if os.getppid() != int(launcher):
        signal.raise_signal(signal.SIGTERM)


def on_signals(action: Callable[[], object]) -> Callable[[], None]:
    """Call ``action`` on the running loop when SIGTERM or SIGINT arrives; returns the function that undoes it."""
    loop = asyncio.get_running_loop()
    installed: list[int] = []
    for sig in SIGNALS:
        try:
            loop.add_signal_handler(sig, action)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            pass

    def uninstall() -> None:
        for sig in installed:
            loop.remove_signal_handler(sig)

    return uninstall


def serve(coro_factory: Callable[[], Awaitable[int]]) -> int:
    """Run one process's coroutine to its exit code; a signal cancels it (exit 0) and its finally blocks run."""

    async def main() -> int:
        task = asyncio.current_task()
        assert task is not None
        uninstall = on_signals(task.cancel)
        try:
            return await coro_factory()
        except asyncio.CancelledError:
            return 0
        finally:
            uninstall()

    return asyncio.run(main())


WORLD = "world"  # the world server's liveliness name
WORLD_GRACE_WALL_S = 5.0
EXIT_WORLD_GONE = 4
EXIT_NO_BUS = 5  # the session never opened: nothing answered at the endpoints given


WORLD_POLL_WALL_S = 1.0  # how often the world's token is also looked up, in case its going away was never delivered


class _Watches(Protocol):
    def watch_alive(self, callback: Callable[[str, bool], None]) -> None: ...

    def alive_now(self, timeout: float = 1.0) -> set[str] | None: ...


async def unless_world_gone(
    bus: _Watches, work: Awaitable[int], who: str, grace: float = WORLD_GRACE_WALL_S, poll: float = WORLD_POLL_WALL_S,
) -> int:
    """Run ``work`` to its exit code, unless the world server's liveliness token, once seen, stays gone for
    ``grace`` seconds: then cancel ``work``, say so on stdout and return ``EXIT_WORLD_GONE``. Nothing a teammate
    does means anything without the world; the grace lets a lease that expired under load come back. The token
    is watched and also looked up every ``poll`` seconds, so a lost notice of its going cannot leave us waiting."""
    loop = asyncio.get_running_loop()
    seen = False
    absent_since: float | None = None

    def saw(alive: bool) -> None:
        nonlocal seen, absent_since
        if alive:
            seen, absent_since = True, None
        elif seen and absent_since is None:
            absent_since = loop.time()

    bus.watch_alive(lambda agent, alive: saw(alive) if agent == WORLD else None)

    async def gone() -> None:
        while True:
            agents = await asyncio.to_thread(bus.alive_now, min(poll, 1.0))
            if agents is not None:
                saw(WORLD in agents)
            if absent_since is not None and loop.time() - absent_since >= grace:
                return
            await asyncio.sleep(poll)

    working = asyncio.ensure_future(work)
    lost = asyncio.ensure_future(gone())
    try:
        await asyncio.wait({working, lost}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        lost.cancel()
        await asyncio.gather(lost, return_exceptions=True)
        if not working.done():
            working.cancel()
            await asyncio.gather(working, return_exceptions=True)
    if working.done() and not working.cancelled():
        return working.result()
    print(f"{who}: the world server is gone (no liveliness for {grace:.0f} s); stopping", flush=True)
    return EXIT_WORLD_GONE


class Shell:
    """One process's life on the bus: ``run`` opens the session, announces ``name``'s liveliness (when ``alive``),
    starts the process's logic and runs it to its exit code (``EXIT_WORLD_GONE`` when ``watch_world`` and the world
    server goes), and on every exit path runs the logic's teardowns, newest first, then hands its part of the run's
    ``recording`` to the recorder and closes the session. Cancellation (a signal, through ``serve``) ends it with
    exit code 0."""

    def __init__(self, config: BusConfig, team: str, name: str, *, alive: bool = False, watch_world: bool = False,
                 faults: FaultPlan | None = None, recording: Recording | None = None) -> None:
        from bus.session import Bus

        self.name = name
        self.bus = Bus(config, team, faults=faults)
        self.recording = recording if recording is not None else Recording.off(name)
        self._alive = alive
        self._watch_world = watch_world
        self._teardowns = AsyncExitStack()

    def on_close(self, teardown: Callable[[], object]) -> None:
        """Call ``teardown`` (awaited if it returns an awaitable) when the process ends, before the bus closes."""

        async def call() -> None:
            result = teardown()
            if inspect.isawaitable(result):
                await result

        self._teardowns.push_async_callback(call)

    async def run(self, start: Callable[[Shell], Awaitable[int]]) -> int:
        """Run the process whose logic ``start`` sets up (registering its teardowns) and returns as an awaitable."""
        from bus.session import BusUnreachable

        try:
            try:
                self.bus.open()
            except BusUnreachable as exc:  # one line, no traceback: a wrong --connect is the user's to fix
                print(f"{self.name}: {exc}", file=sys.stderr, flush=True)
                return EXIT_NO_BUS
            if self._alive:
                self.bus.declare_alive(self.name)
            work = start(self)
            return await (unless_world_gone(self.bus, work, self.name) if self._watch_world else work)
        except asyncio.CancelledError:
            return 0
        finally:
            try:
                await self._teardowns.aclose()
            finally:
                try:
                    self.recording.close()
                finally:
                    self.bus.close()
