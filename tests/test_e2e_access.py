"""End to end with membership: `hrteam run --tls` on a two-robot task while an outsider attacks the team's router.

The outsider joins as a certificate from another CA (named like a teammate), with no certificate, as a non-member
certified by the team's CA, and as a member (pr2's grasp module) acting outside its role; all the while it claims
nodes, commands and stops arms, forges events and statuses. The team must complete as usual and none of it may
reach anyone: the team's own observer sees the teammates' claims but not one outsider message, the world never
starts the outsider's commands, the recorder never records its events and the outsider receives nothing.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from agents.invariants import check
from bus.config import BusConfig, free_port
from bus.keys import Keys
from bus.security import MemberTls, issue, load_ca, make_ca, write_issued
from scenarios.schema import load_scenario
from tests.access_outsider import STATUS_CLOCK
from tests.conftest import Procs, processes_with

ROOT = Path(__file__).resolve().parent.parent
# Objects both robots handle reliably: the test is about membership, not about grasping a tall teapot.
SMALL = Path(__file__).resolve().parent / "scenarios" / "two-robots-small.yaml"


def wait_for_port(port: int, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"the team's router never listened on {port}")


class Observer:
    """A session holding the team's own ``launcher`` certificate: it sees what the router lets members see."""

    def __init__(self, tls: MemberTls, endpoint: str, keys: Keys, marker: str) -> None:
        self.marker = marker.encode()
        self.lock = threading.Lock()
        self.claims: dict[str, int] = {}
        self.from_outsider: list[str] = []
        self.session = zenoh.open(BusConfig(mode="client", connect=(endpoint,), tls=tls).to_zenoh())
        self.subscriber = self.session.declare_subscriber(keys.everything(), self._on_sample)

    def _outsiders(self, key: str, payload: bytes) -> bool:
        """Whether a sample is one the outsider sent: marked, a stop (no teammate stops an arm in this scenario), a
        claim at clock 0 (a teammate ticks before claiming) or a status stamped far past any teammate's clock."""
        if self.marker in payload or "/world/stop/" in key:
            return True
        if "/peer/claim/" in key:
            return json.loads(payload).get("clock") == 0
        if "/peer/status/" in key:
            return json.loads(payload).get("clock", 0) >= STATUS_CLOCK
        return False

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self.lock:
            if self._outsiders(key, payload):
                self.from_outsider.append(key)
            if "/peer/claim/" in key:
                agent = key.rsplit("/", 1)[-1]
                self.claims[agent] = self.claims.get(agent, 0) + 1

    def close(self) -> None:
        try:
            self.subscriber.undeclare()
        finally:
            self.session.close()


@pytest.mark.timeout(240)
def test_outsiders_are_refused_while_the_team_completes(tmp_path: Path, procs: Procs) -> None:
    team = "access" + uuid.uuid4().hex[:8]
    marker = "outsider" + uuid.uuid4().hex[:6]
    certs, foreign, out = tmp_path / "certs", tmp_path / "foreign", tmp_path / "run"
    made = subprocess.run([sys.executable, "-m", "cli", "certs", str(SMALL), "--out", str(certs)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    foreign.mkdir()
    other_ca = make_ca("not the team's CA")
    write_issued(foreign, issue(other_ca, "pr2"))  # a teammate's name, another CA
    team_ca = load_ca(certs)
    assert team_ca is not None
    write_issued(foreign, issue(team_ca, "mallory"))  # the team's CA, not a member
    scenario = load_scenario(SMALL)
    robots = [t.name for t in scenario.teammates]
    behaviors = sorted(b.label for b in scenario.behaviors())
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"

    started = time.monotonic()
    run = procs.start([sys.executable, "-m", "cli", "run", "--no-record", str(SMALL), "--speed", "10", "--out",
                       str(out),
                       "--team", team, "--timeout", "180", "--tls", str(certs), "--port", str(port)])
    wait_for_port(port, 60)
    outsider = procs.python(
        "tests/access_outsider.py", "--connect", endpoint, "--team", team, "--ca", str(certs / "ca.pem"),
        "--marker", marker, "--robots", *robots, "--behaviors", *behaviors,
        "--identity", f"foreign:{foreign / 'pr2.pem'}:{foreign / 'pr2.key'}",
        "--identity", "nocert::",
        "--identity", f"mallory:{foreign / 'mallory.pem'}:{foreign / 'mallory.key'}",
        "--identity", f"grasp-pr2:{certs / 'grasp-pr2.pem'}:{certs / 'grasp-pr2.key'}",
    )
    observer = Observer(MemberTls.load(certs, "launcher", team), endpoint, Keys(team), marker)
    try:
        stdout, stderr = run.communicate(timeout=200)
    finally:
        observer.close()
    wall = time.monotonic() - started
    outsider.send_signal(signal.SIGTERM)
    o_out, o_err = outsider.communicate(timeout=30)

    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(out.glob("*.log")))
    assert run.returncode == 0, stdout[-3000:] + stderr[-3000:] + logs
    attempts = json.loads(o_out.strip().splitlines()[-1])
    by_name = {i["name"]: i for i in attempts["identities"]}
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    world_log = (out / "world.log").read_text()

    # the team completed as without an outsider
    assert summary["success"] is True and summary["violations"] == []
    assert check(scenario.task, events) == []
    assert set(summary["allocation"].values()) == set(robots), summary["allocation"]
    assert "done 3/3" in stdout
    # the outsider kept trying the whole run, under every identity
    assert attempts["rounds"] >= 10, attempts
    assert all(i["puts"] > 0 for i in by_name.values()), attempts
    # no certificate, or one from another CA: no link at all
    assert by_name["foreign"]["links"] == 0 and by_name["nocert"]["links"] == 0, attempts
    # a team-CA certificate opens a link, and access control lets nothing through it either way
    assert by_name["mallory"]["links"] >= 1 and by_name["grasp-pr2"]["links"] >= 1, attempts
    assert all(i["samples"] == 0 for i in by_name.values()), attempts
    assert all(by_name[n]["tokens"] == 0 for n in ("foreign", "nocert", "mallory")), attempts
    # nobody on the team got any of it, while the teammates' own claims went round
    assert observer.from_outsider == [], observer.from_outsider[:10]
    assert all(observer.claims.get(r, 0) > 0 for r in robots), observer.claims
    assert set(observer.claims) <= set(robots), observer.claims
    assert marker not in world_log and "stopping" not in world_log and "nothing to stop" not in world_log
    assert all(e["agent"] in robots and marker not in e.get("detail", "") for e in events)
    assert processes_with(team) == [], "child processes outlived the run"
    print(f"access e2e: {wall:.1f}s wall, {attempts['rounds']} outsider rounds")
