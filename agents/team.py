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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from agents.recorder import Recorder
from bus.config import BusConfig, loopback_endpoint
from agents.robot import EXIT_IMPOSSIBLE
from bus.messages import WorldState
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


def end_processes(procs: Sequence[subprocess.Popen], grace: float = 5.0) -> None:
    """SIGTERM every process still running, then wait; one that outlives ``grace`` seconds is killed."""
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_file: TextIO


@dataclass
class Children:
    """The processes this launcher started; ``stop_all`` ends each by its pid."""

    items: list[Child] = field(default_factory=list)

    def start(self, name: str, args: list[str], log_path: Path, terminal: bool = False) -> Child:
        """Start ``hrteam ARGS`` logging to ``log_path``; a ``terminal`` child keeps this terminal for its dialog."""
        log_file = log_path.open("w", encoding="utf-8")
        proc = subprocess.Popen(
            [sys.executable, "-m", "cli", *args],
            stdin=None if terminal else subprocess.DEVNULL,
            stdout=None if terminal else log_file,
            stderr=log_file if terminal else subprocess.STDOUT,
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
    metric: str | None = None
    grasping: bool = True
    interactive: tuple[str, ...] = ()
    fault_args: tuple[str, ...] = ()
    kill: tuple[tuple[str, float], ...] = ()  # (teammate, T): kill -9 it T simulated s after it began working
    revive_after: float | None = None  # restart a killed teammate this many simulated seconds later
    tls: Path | None = None
    port: int | None = None


@dataclass
class RunResult:
    exit_code: int
    summary: dict
    out_dir: Path


def _progress(rec: Recorder, total: int, started: float) -> str:
    working = ", ".join(f"{a}: {n}" for a, n in sorted(rec.working().items())) or "nobody working"
    return f"[{time.time() - started:6.1f}s] done {rec.done_count()}/{total} | {working}"


def _why(child: Child, out_dir: Path) -> str:
    """One line on how a child ended, from its exit code and the last line of its log."""
    log_path = out_dir / f"{child.name}.log"
    code = child.proc.returncode
    if code == EXIT_IMPOSSIBLE:
        lines = [x for x in log_path.read_text(errors="replace").splitlines() if "task cannot complete" in x]
        return lines[-1] if lines else f"{child.name}: task cannot complete"
    return f"{child.name} died (exit {code}, see {log_path})"


async def _wait_for(up: asyncio.Event, proc: Child, what: str, log_path: Path, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while not up.is_set():
        if proc.proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not start (see {log_path})")
        await asyncio.sleep(0.05)


def goal_count(scenario: Scenario) -> int:
    """How many behaviors a complete run does: all of them but the unused alternatives of each OR."""
    return len(scenario.behaviors()) - sum(len(n.children) - 1 for _, n in scenario.task.walk() if n.type == "OR")


async def run_team(scenario: Scenario, scenario_path: Path, out_dir: Path, opts: RunOptions) -> RunResult:
    """Launch world, grasp modules and robots; record the run; stop everything; write summary and pictures."""
    started = time.time()
    endpoint = loopback_endpoint(opts.port)
    tls = None
    if opts.tls is not None:
        from bus.security import MemberTls, tls_endpoint

        tls, endpoint = MemberTls.load(opts.tls, "launcher", opts.team), tls_endpoint(endpoint)
    bus = Bus(BusConfig(mode="router", listen=(endpoint,), tls=tls), opts.team).open()
    rec = Recorder(out_dir, scenario, started)
    children = Children()
    world_up = asyncio.Event()
    total = goal_count(scenario)
    metric = opts.metric or scenario.metric.mode
    ended = "timeout"
    crashed: list[str] = []  # robots that died mid-run while others carried on: never silent, never "clean"
    say = (lambda *_: None) if opts.quiet else (lambda line: print(line, flush=True))
    try:
        rec.listen(bus)
        sim = [0.0]

        def on_world(msg: WorldState, _key: str) -> None:
            sim[0] = max(sim[0], msg.sim_time)
            world_up.set()

        bus.subscribe(bus.keys.world_state(), WorldState, on_world)
        bus.declare_alive("launcher")
        common = ["--connect", endpoint, "--team", opts.team, "--verbose", *opts.fault_args]
        if opts.tls is not None:
            common += ["--tls", str(opts.tls.resolve())]
        scen = str(scenario_path)
        world = children.start(
            "world", ["world", scen, *common, "--speed", str(opts.speed), "--seed", str(opts.seed)], out_dir / "world.log"
        )
        await _wait_for(world_up, world, "world server", out_dir / "world.log")
        robot_names = [t.name for t in scenario.teammates]
        if opts.grasping:
            for name in robot_names:
                children.start(f"grasp-{name}", ["grasp", name, scen, *common, "--seed", str(opts.seed)],
                               out_dir / f"grasp-{name}.log")
        member_args = {name: ["robot", name, scen, *common, "--metric", metric, "--seed", str(opts.seed)]
                       for name in robot_names}
        members = [children.start(name, member_args[name], out_dir / f"{name}.log") for name in robot_names]
        for h in scenario.humans:
            play = h.name in opts.interactive
            args = ["human", h.name, scen, *common, "--seed", str(opts.seed), *(["--interactive"] if play else [])]
            member_args[h.name] = args
            members.append(children.start(h.name, args, out_dir / f"{h.name}.log", terminal=play))
        killed: list[Child] = []
        kills = list(opts.kill)
        revivals: list[tuple[float, str]] = []
        say(f"hrteam: {scenario.name} ({metric}): {len(children.items)} processes started, events in {out_dir}")
        last = ""
        deadline = time.monotonic() + opts.timeout
        while True:
            line = _progress(rec, total, started)
            if line.split("|", 1)[1] != last.split("|", 1)[-1]:
                say(line)
                last = line
            for item in list(kills):
                who, after = item
                begun = next((e["sim_time"] for e in rec.events if e["agent"] == who and e.get("state") == "working"),
                             None)
                into = sim[0] - begun if begun is not None else -1.0
                victim = next((c for c in members if c.name == who and c.proc.poll() is None), None)
                if victim is None or into < after:
                    continue
                kills.remove(item)
                at = time.time()
                victim.proc.send_signal(signal.SIGKILL)
                victim.proc.wait()
                rec.on_left(who, at)  # dated by the kill: peers may react to the lost token before the recorder does
                members.remove(victim)
                killed.append(victim)
                say(f"hrteam: killed {who} (pid {victim.proc.pid}) {into:.1f} s (simulated) after it began working")
                if opts.revive_after is not None:
                    revivals.append((sim[0] + opts.revive_after, who))
            for item in [r for r in revivals if sim[0] >= r[0]]:
                revivals.remove(item)
                n = sum(c.name == item[1] for c in killed)
                members.append(children.start(item[1], member_args[item[1]], out_dir / f"{item[1]}-restart{n}.log"))
                say(f"hrteam: restarted {item[1]} at {sim[0]:.1f} s simulated")
            dead = [c for c in children.items if c.proc.poll() is not None and c not in killed
                    and (c.proc.returncode != 0 or c not in members)]
            for c in dead:
                others = [r for r in members if r is not c and r.name in robot_names and r.proc.poll() is None]
                if c in members and c.name in robot_names and c.proc.returncode != EXIT_IMPOSSIBLE and others:
                    why = _why(c, out_dir)  # a robot crashed: its peers release its claims and finish its work
                    say(f"hrteam: {why}; the team carries on without it")
                    rec.on_left(c.name, time.time())
                    crashed.append(why)
                    members.remove(c)
                    killed.append(c)
                    dead.remove(c)
            if dead:
                ended = _why(dead[0], out_dir)
                break
            if all(r.proc.poll() == 0 for r in members):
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
        summary = rec.summary(
            scenario, ended=ended, wall_s=time.time() - started,
            extra={"metric": metric, "speed": opts.speed, "seed": opts.seed, "crashed": crashed},
        )
        rec.write_scores()
        rec.write_timeline(metric)
    ok = summary["success"]
    print(f"hrteam: {'success' if ok else 'FAILED'}: {ended}; allocation {summary['allocation']}", flush=True)
    for why in crashed:
        print(f"hrteam: crashed mid-run: {why}", flush=True)
    for v in summary["violations"]:
        print(f"hrteam: violation: {v}", flush=True)
    return RunResult(0 if ok else 1, summary, out_dir)
