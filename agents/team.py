"""The one-machine launcher: starts the world server and every robot teammate as OS processes and watches them.

The launcher's own bus session is the team's Zenoh router (every child connects to it) and hosts the
recorder. Every child is ended by its pid on completion, failure, Ctrl-C or the launcher's own death.
"""

from __future__ import annotations

import asyncio
import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from agents.recorder import Recorder
from bus.config import BusConfig, loopback_endpoint
from bus.messages import NodeEvent, WorldState
from bus.session import Bus
from scenarios.schema import Scenario

log = logging.getLogger("hrteam.team")
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the launcher dies, however it dies."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_file: TextIO


@dataclass
class Children:
    """The processes this launcher started; ``stop_all`` ends each by its pid."""

    items: list[Child] = field(default_factory=list)

    def start(self, name: str, args: list[str], log_path: Path) -> Child:
        log_file = log_path.open("w", encoding="utf-8")
        proc = subprocess.Popen(
            [sys.executable, "-m", "cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            cwd=Path(__file__).resolve().parent.parent,
        )
        child = Child(name, proc, log_file)
        self.items.append(child)
        return child

    def stop(self, child: Child, grace: float = 5.0) -> None:
        if child.proc.poll() is None:
            child.proc.send_signal(signal.SIGTERM)
            try:
                child.proc.wait(grace)
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()
        child.log_file.close()

    def stop_all(self) -> None:
        for child in reversed(self.items):
            self.stop(child)


@dataclass
class RunOptions:
    speed: float = 1.0
    seed: int = 0
    team: str = "team"
    timeout: float = 900.0
    quiet: bool = False


@dataclass
class RunResult:
    exit_code: int
    summary: dict
    out_dir: Path


def _progress(rec: Recorder, total: int, started: float) -> str:
    working = ", ".join(f"{a}: {n}" for a, n in sorted(rec.working().items())) or "nobody working"
    return f"[{time.time() - started:6.1f}s] done {rec.done_count()}/{total} | {working}"


async def run_team(scenario: Scenario, scenario_path: Path, out_dir: Path, opts: RunOptions) -> RunResult:
    """Launch world + robots, record the run, stop everything, and write the summary."""
    started = time.time()
    endpoint = loopback_endpoint()
    bus = Bus(BusConfig(mode="router", listen=(endpoint,)), opts.team).open()
    rec = Recorder(out_dir, started)
    children = Children()
    world_state: list[WorldState] = []
    total = len(scenario.behaviors()) - sum(
        len(n.children) - 1 for _, n in scenario.task.walk() if n.type == "OR"
    )
    ended = "timeout"
    say = (lambda *_: None) if opts.quiet else (lambda line: print(line, flush=True))
    try:
        bus.subscribe(bus.keys.events(), NodeEvent, rec.on_event)
        bus.subscribe(bus.keys.world_state(), WorldState, lambda m, _k: world_state[:] or world_state.append(m))
        bus.declare_alive("launcher")
        common = ["--connect", endpoint, "--team", opts.team]
        world = children.start(
            "world",
            ["world", str(scenario_path), *common, "--speed", str(opts.speed), "--seed", str(opts.seed)],
            out_dir / "world.log",
        )
        deadline = time.monotonic() + 60
        while not world_state:
            if world.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"world server did not start (see {out_dir / 'world.log'})")
            await asyncio.sleep(0.05)
        robots = [
            children.start(t.name, ["robot", t.name, str(scenario_path), *common], out_dir / f"{t.name}.log")
            for t in scenario.teammates
        ]
        say(f"hrteam: {scenario.name}: world + {len(robots)} robots started, events in {out_dir}")
        last_line = ""
        deadline = time.monotonic() + opts.timeout
        while True:
            line = _progress(rec, total, started)
            if line.split("|", 1)[1] != last_line.split("|", 1)[-1]:
                say(line)
                last_line = line
            dead = [c for c in children.items if c.proc.poll() not in (None, 0) or (c is world and c.proc.poll() is not None)]
            if dead:
                c = dead[0]
                ended = f"{c.name} died (exit {c.proc.returncode}, see {out_dir / (c.name + '.log')})"
                break
            if all(r.proc.poll() == 0 for r in robots):
                ended = "complete"
                break
            if time.monotonic() > deadline:
                ended = f"timeout after {opts.timeout:.0f}s"
                break
            await asyncio.sleep(0.1)
    except (asyncio.CancelledError, KeyboardInterrupt):
        ended = "interrupted"
        raise
    except RuntimeError as exc:
        ended = str(exc)
    finally:
        children.stop_all()
        await asyncio.sleep(0.2)
        bus.close()
        rec.close()
        summary = rec.summary(scenario, ended=ended, wall_s=time.time() - started, extra={"speed": opts.speed, "seed": opts.seed})
    ok = summary["success"]
    say(f"hrteam: {'success' if ok else 'FAILED'}: {ended}; allocation {summary['allocation']}")
    for v in summary["violations"]:
        say(f"hrteam: violation: {v}")
    return RunResult(0 if ok else 1, summary, out_dir)
