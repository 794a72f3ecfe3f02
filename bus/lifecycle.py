"""Process lifecycle: SIGTERM and SIGINT end a teammate's coroutine so its bus session closes (Zenoh hangs otherwise)."""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Awaitable, Callable

SIGNALS = (signal.SIGTERM, signal.SIGINT)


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
