"""The run recorder as a process of its own, for a team spread over several hosts (``hrteam run`` keeps its
recorder inside the launcher, which a multi-host run does not have).

Connects to the team's router as a client and records what the launcher's recorder does into
``OUT/events.jsonl``; prints ``recorder ready`` once connected and ``world up`` at the first world state. It ends
by itself once every robot of the scenario has been seen and has left (each exits when its task is done):
``complete`` when every behavior a complete run needs is done, else how many were. A line on stdin ends it
early and is recorded as how the run ended; SIGTERM or Ctrl-C ends it as interrupted. ``summary.json`` and
``grasp_scores.csv`` are written on every exit path, and the bus session is closed.
"""

from __future__ import annotations

import asyncio
import json
import socket
import sys
import time
import uuid
from pathlib import Path

from agents.recorder import Recorder
from agents.team import goal_count
from agents.viewer import grpc_url, start_recorder
from bus.config import BusConfig
from bus.lifecycle import Shell
from bus.messages import WorldState
from scenarios.schema import Scenario

__all__ = ["record"]


async def _stdin_line() -> str:
    """The first line on stdin without blocking the loop; never returns when stdin is closed or not a pipe."""
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader()
    try:
        transport, _ = await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    except (ValueError, OSError):
        await asyncio.Event().wait()
    try:
        line = await reader.readline()
        if not line:
            await asyncio.Event().wait()  # end of file (e.g. started in the background): wait for the robots
        return line.decode(errors="replace").strip()
    finally:
        transport.close()


async def record(sc: Scenario, config: BusConfig, team: str, out: Path, connect_wait: float = 30.0,
                 rerun_port: int | None = None) -> int:
    """Record one run until the robots have all left, or stdin says how it ended; write events and summary. With
    ``rerun_port``, also host the run's rerun recorder there for every host (``OUT/recording.rrd``), printing
    the ``--record`` and ``--run-id`` every process of the run is to be given."""
    started = time.time()
    recorder = None
    if rerun_port is not None:
        out.mkdir(parents=True, exist_ok=True)
        recorder = start_recorder(out, rerun_port, bind="0.0.0.0")  # before the bus: no Zenoh threads yet
        print(f"rerun recorder: --record {grpc_url(rerun_port, socket.gethostname())} --run-id {uuid.uuid4()}",
              flush=True)
    rec = Recorder(out, sc, started)
    robots = {t.name for t in sc.teammates}
    seen: set[str] = set()
    gone: set[str] = set()
    all_left = asyncio.Event()
    ended = "interrupted"
    world_seen = False

    def on_world(_m: WorldState, _k: str) -> None:
        nonlocal world_seen
        if not world_seen:
            world_seen = True
            print("world up", flush=True)

    def on_alive(agent: str, alive: bool) -> None:
        if agent in robots:
            (seen if alive else gone).add(agent)
            if seen == robots and gone >= robots:
                all_left.set()

    def summarise() -> None:
        rec.close()
        summary = rec.summary(sc, ended=ended, wall_s=time.time() - started, extra={"recorder": "hrteam record"})
        rec.write_scores()
        print(json.dumps({k: summary[k] for k in ("success", "ended", "allocation", "violations")}), flush=True)

    async def start(shell: Shell) -> int:
        nonlocal ended
        bus = shell.bus
        rec.listen(bus)
        bus.subscribe(bus.keys.world_state(), WorldState, on_world)
        bus.watch_alive(on_alive)
        deadline = time.monotonic() + connect_wait
        while bus.peers_connected() == 0:
            if time.monotonic() > deadline:
                print(f"recorder: no router reachable at {', '.join(config.connect)} after {connect_wait:.0f}s",
                      flush=True)
                ended = "recorder could not connect"
                return 1
            await asyncio.sleep(0.05)
        print("recorder ready", flush=True)
        line = asyncio.ensure_future(_stdin_line())
        left = asyncio.ensure_future(all_left.wait())
        try:
            await asyncio.wait({line, left}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            line.cancel()
            left.cancel()
        if line.done() and not line.cancelled():
            ended = line.result() or "stopped without an outcome"
        else:
            await asyncio.sleep(0.5)  # the robots' last status messages
            done, total = rec.done_count(), goal_count(sc)
            ended = "complete" if done >= total else f"every robot left with {done}/{total} behaviors done"
        return 0

    shell = Shell(config, team, "recorder", alive=True)
    if recorder is not None:
        shell.on_close(recorder.stop)
    shell.on_close(summarise)  # before the session opens: written even when it cannot
    return await shell.run(start)
