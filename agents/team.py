"""The one-machine launcher: starts the world server and every robot teammate as OS processes and watches them.

The launcher's own bus session is the team's Zenoh router (every child connects to it) and hosts the
recorder. Every child is ended by its pid on completion, failure, Ctrl-C or the launcher's own death (each child
asks the kernel for that itself at start-up: ``bus.lifecycle.end_with_launcher``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from agents.recorder import Recorder
from agents.robot import EXIT_IMPOSSIBLE
from agents.speed import SpeedMeter, busiest, cpu_seconds, team_speed
from agents.viewer import RECORDING_FILE, RerunProcess, layout, start_recorder, start_viewer
from bus.config import BusConfig, loopback_endpoint
from bus.lifecycle import LAUNCHER_ENV
from bus.messages import WorldState
from bus.recording import EVENTS, SUMMARY, Recording
from bus.session import Bus
from scenarios.schema import Scenario

if TYPE_CHECKING:
    from agents.dashboard_web import Served

log = logging.getLogger("hrteam.team")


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
        """Start ``hrteam ARGS`` logging to ``log_path``; a ``terminal`` child keeps this terminal for its dialog.
        No Python runs between fork and exec (this process has Zenoh's threads): the child itself arranges to end
        with this process, told by ``LAUNCHER_ENV``."""
        log_file = log_path.open("w", encoding="utf-8")
        proc = subprocess.Popen(
            [sys.executable, "-m", "cli", *args],
            stdin=None if terminal else subprocess.DEVNULL,
            stdout=None if terminal else log_file,
            stderr=log_file if terminal else subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1", LAUNCHER_ENV: str(os.getpid())},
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

    def stop_all(self, grace: float = 5.0) -> None:
        """SIGTERM to every child still running at once, then each waited for by its pid (killed if it outlives
        ``grace``): each closes its bus session as it ends, and they need not take turns."""
        for child in reversed(self.items):
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for child in reversed(self.items):
            self.stop(child, grace=max(0.0, deadline - time.monotonic()))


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
    record: bool = False  # every process logs into OUT/recording.rrd (``hrteam run`` records unless --no-record)
    view: bool = False  # and into a live viewer
    dashboard_port: int | None = None  # serve the dashboard on this loopback port (0: a free one); None: no dashboard
    web: tuple[str, ...] = ()  # people played from the dashboard


@dataclass
class RunResult:
    exit_code: int
    summary: dict
    out_dir: Path


PROGRESS_EVERY_WALL_S = 10.0  # a progress line at least this often, for the speed, when nothing else changed
CPU_SAMPLE_WALL_S = 1.0  # how often the children's CPU seconds are read, for naming the busiest


def _team_state(rec: Recorder, total: int) -> str:
    working = ", ".join(f"{a}: {n}" for a, n in sorted(rec.working().items())) or "nobody working"
    return f"done {rec.done_count()}/{total} | {working}"


def _speed_text(meter: SpeedMeter) -> str:
    now, overall = meter.recent(), meter.overall()
    if overall is None:
        return "speed -"
    return f"speed {now if now is not None else overall:.1f}x now, {overall:.1f}x overall (asked {meter.asked:g}x)"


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


class Launch:
    """One run of a scenario's team on this machine, in named steps: ``start`` the processes, apply the ``fault
    schedule`` (planned kills and restarts), ``reap`` the children that ended, ``close`` everything and
    ``summarise``; ``run`` takes them in turn."""

    def __init__(self, scenario: Scenario, scenario_path: Path, out_dir: Path, opts: RunOptions) -> None:
        self.scenario, self.scenario_path, self.out_dir, self.opts = scenario, scenario_path, out_dir, opts
        self.started = time.time()
        self.metric = opts.metric or scenario.metric.mode
        self.total = goal_count(scenario)
        self.robot_names = [t.name for t in scenario.teammates]
        self.children = Children()
        self.members: list[Child] = []  # the robots and people the run waits for
        self.killed: list[Child] = []  # members gone while the team carries on: planned kills and crashes
        self.crashed: list[str] = []  # robots that died mid-run while others carried on: never silent, never "clean"
        self.member_args: dict[str, list[str]] = {}
        self.kills = list(opts.kill)
        self.revivals: list[tuple[float, str]] = []  # (simulated time due, teammate)
        self.sim = 0.0  # the latest simulated time the world reported
        self.world_up = asyncio.Event()
        self.paced_by: set[str] = set()  # robots whose grasp scores held the world back (``world.pacing``)
        self.speed = SpeedMeter(asked=opts.speed)
        self.speed_warning: str | None = None
        self._cpu: tuple[float, dict[str, float]] = (time.monotonic(), {})
        self._cpu_before: tuple[float, dict[str, float]] = self._cpu
        self.say: Callable[[str], None] = (lambda _line: None) if opts.quiet else (lambda line: print(line, flush=True))
        self.run_id = str(uuid.uuid4())
        self.rerun: list[RerunProcess] = []  # the recorder, then the viewer
        self.recording = Recording.off("launcher")

    async def run(self) -> RunResult:
        """Launch world, grasp modules and robots; record the run; stop everything; write summary and pictures."""
        self.start_recording()  # before the bus: rerun's processes are started with no Zenoh threads in this one
        endpoint = loopback_endpoint(self.opts.port)
        tls = None
        if self.opts.tls is not None:
            from bus.security import MemberTls, tls_endpoint

            tls, endpoint = MemberTls.load(self.opts.tls, "launcher", self.opts.team), tls_endpoint(endpoint)
        bus = Bus(BusConfig(mode="router", listen=(endpoint,), tls=tls), self.opts.team).open()
        rec = Recorder(self.out_dir, self.scenario, self.started)
        if self.recording.on:
            rec.listeners.append(self._record_event)
        ended = "timeout"
        dashboard = None
        try:
            dashboard = await self.dashboard(bus, rec)
            await self.start(bus, rec, endpoint)
            ended = await self.watch(rec)
        except (asyncio.CancelledError, KeyboardInterrupt):
            ended = "interrupted"
            raise
        except RuntimeError as exc:
            ended = str(exc)
        finally:
            summary = await self.close(bus, rec, ended)
            if dashboard is not None:
                dashboard.web.dash.on_end(summary)
                await dashboard.stop()
        return self.summarise(summary, ended)

    async def dashboard(self, bus: Bus, rec: Recorder) -> Served | None:
        """With ``dashboard_port``, serve the dashboard from this process, following the bus and the recorder."""
        if self.opts.dashboard_port is None:
            return None
        from agents.dashboard_web import live

        try:
            served = await live(bus, self.scenario, rec, speed=self.opts.speed, web_people=self.opts.web,
                                port=self.opts.dashboard_port)
        except OSError as exc:
            raise RuntimeError(f"the dashboard cannot listen on port {self.opts.dashboard_port}: {exc}") from None
        print(f"hrteam: dashboard at {served.url}", flush=True)
        return served

    def start_recording(self) -> None:
        """Start the run's recorder (and the live viewer with ``view``); this process logs the events into it."""
        if not (self.opts.record or self.opts.view):
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.opts.record:
            self.rerun.append(start_recorder(self.out_dir))
        if self.opts.view:
            viewer = start_viewer(log_path=self.out_dir / "viewer.log")
            self.rerun.append(viewer)
            self.say(f"hrteam: viewer: {viewer.address}")
        self.recording = Recording(self.run_id, [r.url for r in self.rerun], "launcher")
        self.recording.blueprint(layout(self.robot_names, tuple(h.name for h in self.scenario.humans)))

    def _record_args(self) -> list[str]:
        if not self.recording.on:
            return []
        return [*(a for r in self.rerun for a in ("--record", r.url)), "--run-id", self.run_id]

    def _record_event(self, row: dict) -> None:
        """One row of events.jsonl into the recording, as the recorder writes it."""
        text = " ".join(f"{k}={v}" for k, v in row.items() if k not in ("t", "sim_time"))
        self.recording.text(EVENTS, text, sim_s=row.get("sim_time"))

    async def start(self, bus: Bus, rec: Recorder, endpoint: str) -> None:
        """Record from the bus, then start the world server (and wait for its first state), a grasp module per robot,
        the robots and the people."""
        rec.listen(bus)
        bus.subscribe(bus.keys.world_state(), WorldState, self._on_world)
        bus.declare_alive("launcher")
        opts, out_dir, scen = self.opts, self.out_dir, str(self.scenario_path)
        if self.scenario_path.resolve() != (out_dir / "scenario.yaml").resolve():
            shutil.copyfile(self.scenario_path, out_dir / "scenario.yaml")  # for `hrteam dashboard RUN_DIR`
        common = ["--connect", endpoint, "--team", opts.team, "--verbose", *opts.fault_args, *self._record_args()]
        if opts.tls is not None:
            common += ["--tls", str(opts.tls.resolve())]
        seed = ["--seed", str(opts.seed)]
        world = self.children.start("world", ["world", scen, *common, "--speed", str(opts.speed), *seed],
                                    out_dir / "world.log")
        if opts.grasping:
            for name in self.robot_names:
                self.children.start(f"grasp-{name}", ["grasp", name, scen, *common, *seed],
                                    out_dir / f"grasp-{name}.log")
        for name in self.robot_names:
            self.member_args[name] = ["robot", name, scen, *common, "--metric", self.metric, *seed]
            self.members.append(self.children.start(name, self.member_args[name], out_dir / f"{name}.log"))
        for h in self.scenario.humans:
            play = h.name in opts.interactive
            how = ["--interactive"] if play else ["--web"] if h.name in opts.web else []
            self.member_args[h.name] = ["human", h.name, scen, *common, *seed, *how]
            self.members.append(self.children.start(h.name, self.member_args[h.name], out_dir / f"{h.name}.log",
                                                    terminal=play))
        self.say(f"hrteam: {self.scenario.name} ({self.metric}): {len(self.children.items)} processes started, "
                 f"events in {out_dir}")
        await _wait_for(self.world_up, world, "world server", out_dir / "world.log")

    def _on_world(self, msg: WorldState, _key: str) -> None:
        self.sim = max(self.sim, msg.sim_time)
        self.speed.observe(time.monotonic(), msg.sim_time)
        if msg.paced_by:
            self.paced_by.update(msg.paced_by)
        self.world_up.set()

    async def watch(self, rec: Recorder) -> str:
        """Show progress, apply the fault schedule and reap, every 0.1 s, until the run ends; how it ended."""
        last, shown, begun = "", 0.0, False
        deadline = time.monotonic() + self.opts.timeout
        while True:
            if not begun and rec.events:
                begun = True
                self.speed.restart()
            state, now = _team_state(rec, self.total), time.monotonic()
            if state != last or now - shown >= PROGRESS_EVERY_WALL_S:
                self.say(f"[{time.time() - self.started:6.1f}s] {state} | {_speed_text(self.speed)}")
                last, shown = state, now
            self.watch_speed(now)
            self.fault_schedule(rec)
            ended = self.reap(rec)
            if ended is not None:
                return ended
            if time.monotonic() > deadline:
                return f"timeout after {self.opts.timeout:.0f}s"
            await asyncio.sleep(0.1)

    def watch_speed(self, now: float) -> None:
        """Sample the children's CPU; warn once when the world has fallen behind ``--speed``, naming the busiest."""
        if now - self._cpu[0] >= CPU_SAMPLE_WALL_S:
            used = {c.name: cpu_seconds(c.proc.pid) for c in self.children.items if c.proc.poll() is None}
            self._cpu_before, self._cpu = self._cpu, (now, {n: s for n, s in used.items() if s is not None})
        if not self.speed.warn_due(now):
            return
        recent = self.speed.recent() or 0.0
        top = busiest(self._cpu_before[1], self._cpu[1], self._cpu[0] - self._cpu_before[0])
        who = f"; the busiest process is {top[0]} at {100 * top[1]:.0f} % of a core" if top else ""
        paced = (f"; simulated time waited for the grasp scores of {', '.join(sorted(self.paced_by))}"
                 if self.paced_by else "")
        self.speed_warning = (f"the world runs at {recent:.1f}x, under {100 * self.speed.slow_ratio:.0f} % of "
                              f"--speed {self.opts.speed:g}, for {self.speed.slow_for_wall_s:g} s{paced}{who}")
        self.say(f"hrteam: warning: {self.speed_warning}")

    def fault_schedule(self, rec: Recorder) -> None:
        """kill -9 each planned victim once it has worked long enough (simulated); restart the killed ones due."""
        for item in list(self.kills):
            who, after = item
            begun = next((e["sim_time"] for e in rec.events if e["agent"] == who and e.get("state") == "working"),
                         None)
            into = self.sim - begun if begun is not None else -1.0
            victim = next((c for c in self.members if c.name == who and c.proc.poll() is None), None)
            if victim is None or into < after:
                continue
            self.kills.remove(item)
            at = time.time()
            victim.proc.send_signal(signal.SIGKILL)
            victim.proc.wait()
            rec.on_left(who, at)  # dated by the kill: peers may react to the lost token before the recorder does
            self.members.remove(victim)
            self.killed.append(victim)
            self.say(f"hrteam: killed {who} (pid {victim.proc.pid}) {into:.1f} s (simulated) after it began working")
            if self.opts.revive_after is not None:
                self.revivals.append((self.sim + self.opts.revive_after, who))
        for due in [r for r in self.revivals if self.sim >= r[0]]:
            self.revivals.remove(due)
            who = due[1]
            n = sum(c.name == who for c in self.killed)
            self.members.append(self.children.start(who, self.member_args[who], self.out_dir / f"{who}-restart{n}.log"))
            self.say(f"hrteam: restarted {who} at {self.sim:.1f} s simulated")

    def reap(self, rec: Recorder) -> str | None:
        """The children that ended since the last look: a robot that crashed while other robots run is reported and
        the team carries on without it; any other failure ends the run. How the run ended, or None while it goes on."""
        dead = [c for c in self.children.items if c.proc.poll() is not None and c not in self.killed
                and (c.proc.returncode != 0 or c not in self.members)]
        fatal = [c for c in dead if not self._carry_on_without(c, rec)]
        if fatal:
            return _why(fatal[0], self.out_dir)
        if all(r.proc.poll() == 0 for r in self.members):
            return "complete"
        return None

    def _carry_on_without(self, child: Child, rec: Recorder) -> bool:
        """Whether the team goes on without this dead child: a robot that crashed (rather than found the task
        impossible) while another robot still runs; its peers release its claims and finish its work."""
        others = [r for r in self.members if r is not child and r.name in self.robot_names and r.proc.poll() is None]
        if child not in self.members or child.name not in self.robot_names or not others:
            return False
        if child.proc.returncode == EXIT_IMPOSSIBLE:
            return False
        why = _why(child, self.out_dir)
        self.say(f"hrteam: {why}; the team carries on without it")
        rec.on_left(child.name, time.time())
        self.crashed.append(why)
        self.members.remove(child)
        self.killed.append(child)
        return True

    async def close(self, bus: Bus, rec: Recorder, ended: str) -> dict:
        """Stop every child, close the bus and the record; write the summary, grasp scores and timeline."""
        self.children.stop_all()
        await asyncio.sleep(0.2)
        bus.close()
        rec.close()
        summary = rec.summary(
            self.scenario, ended=ended, wall_s=time.time() - self.started,
            extra={"metric": self.metric, "speed": self.opts.speed, "speed_achieved": _rounded(team_speed(rec.events)),
                   "speed_warning": self.speed_warning, "seed": self.opts.seed, "crashed": self.crashed,
                   "recording": {"file": RECORDING_FILE, "run_id": self.run_id} if self.opts.record else None},
        )
        rec.write_scores()
        rec.write_timeline(self.metric)
        self.close_recording(summary)
        return summary

    def close_recording(self, summary: dict) -> None:
        """The summary into the recording, then the recorder and the viewer ended."""
        if self.recording.on:
            document = f"```json\n{json.dumps(summary, indent=1)}\n```"
            self.recording.log(SUMMARY, self.recording.archetypes.TextDocument(document, media_type="text/markdown"),
                               sim_s=self.sim)
            self.recording.close()
        if self.opts.view and sys.stdin.isatty():
            self.say("hrteam: the run is over; the viewer stays open until Enter or Ctrl-C")
            with contextlib.suppress(EOFError, KeyboardInterrupt):
                input()
        for proc in self.rerun:
            proc.stop()

    def summarise(self, summary: dict, ended: str) -> RunResult:
        """Say how the run went: success or not, why, the allocation, every crash and violation."""
        ok = summary["success"]
        print(f"hrteam: {'success' if ok else 'FAILED'}: {ended}; allocation {summary['allocation']}", flush=True)
        if summary["speed_achieved"] is not None:
            print(f"hrteam: {self.sim:.1f} s simulated at {summary['speed_achieved']:.2f}x the wall clock "
                  f"(asked {self.opts.speed:g}x)", flush=True)
        for why in self.crashed:
            print(f"hrteam: crashed mid-run: {why}", flush=True)
        for v in summary["violations"]:
            print(f"hrteam: violation: {v}", flush=True)
        return RunResult(0 if ok else 1, summary, self.out_dir)


def _rounded(x: float | None) -> float | None:
    return round(x, 3) if x is not None else None


async def run_team(scenario: Scenario, scenario_path: Path, out_dir: Path, opts: RunOptions) -> RunResult:
    """Launch world, grasp modules and robots; record the run; stop everything; write summary and pictures."""
    return await Launch(scenario, scenario_path, out_dir, opts).run()
