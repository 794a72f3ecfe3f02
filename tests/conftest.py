"""Shared fixtures: a Zenoh router on a free loopback port, and child processes ended by pid on every exit."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bus.config import BusConfig, loopback_endpoint

ROOT = Path(__file__).resolve().parent.parent


class Procs:
    """Processes a test started; every one is ended by its pid when the test ends, however it ends."""

    def __init__(self) -> None:
        self.items: list[subprocess.Popen] = []

    def start(self, args: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("text", True)
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(args, cwd=ROOT, stdin=subprocess.DEVNULL, env=env, **kw)
        self.items.append(proc)
        return proc

    def python(self, *args: str, **kw) -> subprocess.Popen:
        return self.start([sys.executable, *args], **kw)

    def stop_all(self) -> None:
        for p in self.items:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.items:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def procs() -> Iterator[Procs]:
    ps = Procs()
    try:
        yield ps
    finally:
        ps.stop_all()


@pytest.fixture
def router_endpoint() -> str:
    return loopback_endpoint()


@pytest.fixture
async def router(router_endpoint: str):
    """A Zenoh router session in the test process that the test's child processes connect to."""
    from bus.session import Bus

    bus = Bus(BusConfig(mode="router", listen=(router_endpoint,)), "test").open()
    try:
        yield bus
    finally:
        bus.close()
        await asyncio.sleep(0)


def processes_with(tag: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose command line contains ``tag``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if tag in args and state != "Z":
            out.append((int(entry.name), args))
    return out
