"""End to end across hosts: the team's processes in separate network namespaces, joined only by slow, lossy TCP.

Topology (one machine, ``tests/netns.py``): a hub namespace holds a bridge; four host namespaces hang off it by
veth links. Host A runs the Zenoh router (``hrteam router``), the world server and a recorder; host B robot pr2
and its grasp module; host C robot baxter and its grasp module; host D the delaying relay B and C reach the
router through (netem on every host instead, where the kernel has it). Every host drops a few per cent of the
packets it receives (iptables). The run's events must satisfy what the one-machine end-to-end test asks.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
import uuid
import warnings
from collections.abc import Callable
from itertools import pairwise
from pathlib import Path

import pytest

from agents.invariants import check, completions, working_intervals
from bus.config import free_port
from scenarios.schema import load_scenario
from tests.conftest import processes_with
from tests.netns import NetnsError, Network, unavailable
from tests.tcp_relay import Relay

TESTS = Path(__file__).resolve().parent
# A two-robot task over objects both robots handle reliably (THEN, AND and OR): the test is about the network.
SCENARIO = str(TESTS / "scenarios" / "two-robots-small.yaml")
SPEED = 10
PORT = 7447
DELAY_MS = 25.0
JITTER_MS = 10.0
LOSS = 0.03
RUN_WALL_S = 200.0
HRTEAM = [sys.executable, "-m", "cli"]


def _tail(path: Path, chars: int = 2500) -> str:
    return path.read_text(errors="replace")[-chars:] if path.exists() else "(no log)"


def _command(proc: subprocess.Popen[str]) -> list[str]:
    """The program and first arguments ``proc`` runs, after ``ip netns exec HOST``."""
    return [str(a) for a in proc.args[4:8]] if isinstance(proc.args, list) else [str(proc.args)]


def _wait_line(log: Path, text: str, procs: list[subprocess.Popen[str]], seconds: float,
               logs: Callable[[], str]) -> None:
    """Until ``text`` appears in ``log``; fails at once if one of ``procs`` ends first."""
    deadline = time.monotonic() + seconds
    while text not in (log.read_text(errors="replace") if log.exists() else ""):
        ended = [_command(p) for p in procs if p.poll() is not None]
        if ended or time.monotonic() > deadline:
            pytest.fail(f"no {text!r} in {log.name} after {seconds:.0f}s (ended: {ended})\n{logs()}")
        time.sleep(0.05)


def _impair(net: Network, relay_host: str) -> tuple[bool, bool]:
    """Loss on every host, delay by netem where it exists: (whether loss is on, whether the relay carries the delay)."""
    try:
        for host in net.hosts:
            net.drop(host, LOSS)
        lossy = True
    except NetnsError as exc:
        warnings.warn(f"multi-host test runs WITHOUT packet loss: {exc}", stacklevel=2)
        lossy = False
    netem = all(net.netem(h, DELAY_MS, JITTER_MS) for h in net.hosts if h != relay_host)
    return lossy, not netem


class Team:
    """The run's processes by name, started host by host the way a user would on three machines."""

    def __init__(self, net: Network, out: Path, team: str) -> None:
        self.net, self.out, self.team = net, out, team
        self.services: dict[str, subprocess.Popen[str]] = {}
        self.robots: dict[str, subprocess.Popen[str]] = {}
        self.lossy = False
        self.use_relay = False
        self.dropped = 0

    def impaired(self) -> str:
        delay = f"{DELAY_MS:.0f} ± {JITTER_MS:.0f} ms each way via {'the relay' if self.use_relay else 'netem'}"
        loss = f"{LOSS:.0%} loss in on every host ({self.dropped} packets dropped)" if self.lossy else "no loss"
        return f"{delay}; {loss}"

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{_tail(p)}" for p in sorted(self.out.glob("*.log")))

    def _start(self, name: str, host: str, args: list[str], ready: tuple[str, str] | None = None,
               stdin: int = subprocess.DEVNULL) -> subprocess.Popen[str]:
        proc = self.net.run(host, args, self.out / f"{name}.log", name=name, stdin=stdin)
        self.services[name] = proc
        if ready is not None:
            log, text = ready
            _wait_line(self.out / f"{log}.log", text, list({proc, self.services[log]}), 60, self.logs)
        return proc

    def start(self) -> None:
        """A: router, recorder, world; D: the relay (without netem); B: pr2 and its grasp module; C: baxter's."""
        net = self.net
        host_a, host_b, host_c, host_d = net.hosts
        self.lossy, self.use_relay = _impair(net, host_d)
        router_at = f"tcp/{net.ip(host_a)}:{PORT}"
        entry = f"tcp/{net.ip(host_d)}:{PORT}" if self.use_relay else router_at
        team = ["--team", self.team]
        self._start("router", host_a, [*HRTEAM, "router", "--listen", f"tcp/0.0.0.0:{PORT}", *team],
                    ready=("router", "listening"))
        self._start("recorder", host_a, [*HRTEAM, "record", SCENARIO, "--connect", router_at, *team,
                                         "--out", str(self.out)], stdin=subprocess.PIPE)
        if self.use_relay:
            self._start("relay", host_d, [sys.executable, str(TESTS / "tcp_relay.py"),
                                          "--listen", f"{net.ip(host_d)}:{PORT}",
                                          "--target", f"{net.ip(host_a)}:{PORT}",
                                          "--delay", str(DELAY_MS), "--jitter", str(JITTER_MS), "--seed", "1"],
                        ready=("relay", "relay listening"))
        _wait_line(self.out / "recorder.log", "recorder ready", [self.services["recorder"]], 60, self.logs)
        self._start("world", host_a, [*HRTEAM, "world", SCENARIO, "--connect", router_at, *team,
                                      "--speed", str(SPEED), "--verbose"], ready=("recorder", "world up"))
        for host, name in ((host_b, "pr2"), (host_c, "baxter")):
            self._start(f"grasp-{name}", host, [*HRTEAM, "grasp", name, SCENARIO, "--connect", entry, *team,
                                                "--verbose"])
            self.robots[name] = self.net.run(host, [*HRTEAM, "robot", name, SCENARIO, "--connect", entry, *team,
                                                    "--verbose"], self.out / f"{name}.log", name=name)

    def wait(self, seconds: float) -> str:
        """How the run ended: ``complete`` once every robot exited 0, else the first failure or a timeout."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if all(p.poll() == 0 for p in self.robots.values()):
                return "complete"
            failed = [n for n, p in self.robots.items() if p.poll() not in (None, 0)]
            dead = [n for n, p in self.services.items() if p.poll() is not None]
            if failed or dead:
                return f"robot {failed} failed" if failed else f"{dead} died"
            time.sleep(0.1)
        return f"timeout after {seconds:.0f}s"

    def finish(self, ended: str) -> int:
        """The recorder's exit code: it ends by itself once every robot has left (judging the run from what it
        recorded); told how the run ended only when it has not within 30 s."""
        self.dropped = sum(self.net.dropped(h) for h in self.net.hosts)
        recorder = self.services["recorder"]
        try:
            return recorder.wait(30)
        except subprocess.TimeoutExpired:
            assert recorder.stdin is not None
            recorder.stdin.write(ended + "\n")
            recorder.stdin.close()
            return recorder.wait(30)


@pytest.mark.timeout(300)
def test_team_across_three_hosts_over_slow_lossy_tcp(tmp_path: Path) -> None:
    reason = unavailable()
    if reason is not None:
        pytest.skip(f"multi-host test needs network namespaces: {reason}")
    tag = "mh" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    out.mkdir()
    started = time.monotonic()
    with Network(4) as net:
        team = Team(net, out, tag)
        team.start()
        ended = team.wait(RUN_WALL_S)
        recorder_exit = team.finish(ended)
        run_wall = time.monotonic() - started
    assert net.left() == [], f"namespaces left behind: {net.left()}"
    assert all(p.poll() is not None for _, p in net.procs), "a process outlived the test"
    assert processes_with(tag) == [], "child processes outlived the run"

    context = f"{team.impaired()}; {run_wall:.1f}s wall\n{team.logs()}"
    assert ended == "complete", f"{ended}\n{context}"
    assert recorder_exit == 0, context
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    task = load_scenario(SCENARIO).task

    assert summary["success"] is True and summary["ended"] == "complete", (summary, context)
    assert check(task, events) == [], context
    behaviors = {n.label for _, n in task.walk() if n.type == "PLACE"}
    done = summary["allocation"]
    assert len(done) == len(behaviors) - 1, done  # one alternative of the OR, not both
    assert ("PLACE-sugar" in done) != ("PLACE-apple" in done)
    assert set(done.values()) == {"pr2", "baxter"}, done
    intervals = working_intervals(e for e in events if "kind" not in e and "/" not in e["agent"])
    assert {n: len(f) for n, f in completions(intervals).items()} == {n: 1 for n in done}, "a behavior done twice"
    for node in behaviors:
        spans = sorted((iv for iv in intervals if iv.node == node), key=lambda iv: iv.start)
        for a, b in pairwise(spans):
            assert a.agent == b.agent or b.start >= a.end, f"{node}: {a.agent} and {b.agent} worked it at once"
    for agent in ("pr2", "baxter"):
        final = {e["node"]: e["state"] for e in events if e["agent"] == agent}
        assert all(final.get(b) == "done" for b in done), (agent, final)
    assert all(iv.end != float("inf") for iv in intervals), "a teammate was still working at the end"
    assert summary["makespan_s"] > 0 and isinstance(summary["conflicts"], int)
    if team.use_relay:
        through = (out / "relay.log").read_text().count("relay: connection")
        assert through >= 4, f"only {through} connections through the relay; robots and grasp modules use it\n{context}"
    if team.lossy:
        assert team.dropped > 0, f"the loss rules dropped nothing\n{context}"
    print(f"multi-host run: {team.impaired()}; allocation {done}; {run_wall:.1f}s wall, "
          f"makespan {summary['makespan_s']}s")


async def test_relay_delays_each_chunk_and_keeps_order() -> None:
    """The relay alone (no root needed): bytes arrive whole, in order, and no sooner than the delay."""

    async def echo(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        while data := await r.read(65536):
            w.write(data)
            await w.drain()
        w.close()

    server = await asyncio.start_server(echo, "127.0.0.1", 0)
    relay = Relay(("127.0.0.1", free_port()), ("127.0.0.1", server.sockets[0].getsockname()[1]), 20.0, 10.0, seed=1)
    ready = asyncio.Event()
    serving = asyncio.create_task(relay.run(ready))
    writer: asyncio.StreamWriter | None = None
    try:
        await ready.wait()
        reader, writer = await asyncio.open_connection(*relay.listen)
        trips = []
        for i in range(10):
            t0 = time.monotonic()
            writer.write(b"%04d" % i)
            await writer.drain()
            assert await asyncio.wait_for(reader.readexactly(4), 5) == b"%04d" % i
            trips.append(time.monotonic() - t0)
        assert min(trips) >= 2 * 0.010, trips  # at least delay - jitter, each way
        burst = b"".join(b"%06d" % i for i in range(2000)) + bytes(range(256)) * 4000
        for k in range(0, len(burst), 1000):
            writer.write(burst[k:k + 1000])
        await writer.drain()
        assert await asyncio.wait_for(reader.readexactly(len(burst)), 10) == burst
    finally:
        if writer is not None:
            writer.close()
        serving.cancel()
        await asyncio.gather(serving, return_exceptions=True)
        server.close()
        await server.wait_closed()
