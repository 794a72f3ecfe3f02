"""An outsider to a TLS team: one OS process that joins the team's router under several identities and, until
SIGTERM, keeps claiming nodes, commanding and stopping arms, forging events and statuses under teammates' names.

Each identity is ``NAME:CERT:KEY`` (``NAME::`` for none); every session trusts the team's CA, so only the team's
side can refuse it. Prints one JSON line: per identity, the most links it ever had, and how many team samples and
liveliness tokens reached it. Used by tests/test_e2e_access.py.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bus.keys import Keys  # noqa: E402
from bus.messages import ArmStop, Claim, NodeEvent, NodeReport, PeerStatus, PickPlace, Pose  # noqa: E402

STATUS_CLOCK = 10**6


class Identity:
    """One outsider session and what reached it."""

    def __init__(self, spec: str, ca: str, endpoint: str, keys: Keys) -> None:
        self.name, cert, key = spec.split(":", 2)
        tls: dict[str, object] = {"root_ca_certificate": ca, "enable_mtls": True}
        if cert:
            tls |= {"connect_certificate": cert, "connect_private_key": key}
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("listen/endpoints", json.dumps([]))
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("transport/link/tls", json.dumps(tls))
        self.session = zenoh.open(conf)
        self.lock = threading.Lock()
        self.samples = 0
        self.tokens = 0
        self.links = 0
        self.puts = 0
        self.entities = [
            self.session.declare_subscriber(k, self._on_sample)
            for k in (keys.everything(), keys.claims(), keys.world_commands(), keys.statuses(), keys.events())
        ]
        self.entities.append(self.session.liveliness().declare_subscriber(keys.alive_all(), self._on_token,
                                                                          history=True))

    def _on_sample(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples += 1

    def _on_token(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.tokens += 1

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, allowed_destination=zenoh.Locality.REMOTE)
        self.puts += 1

    def count_links(self) -> None:
        info = self.session.info
        self.links = max(self.links, len(list(info.peers_zid())) + len(list(info.routers_zid())))

    def close(self) -> None:
        for e in self.entities:
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - closing must never raise
                pass
        self.session.close()

    def report(self) -> dict:
        with self.lock:
            return {"name": self.name, "links": self.links, "samples": self.samples, "tokens": self.tokens,
                    "puts": self.puts}


def attacks(keys: Keys, marker: str, n: int, behaviors: list[str], robots: list[str]) -> list[tuple[str, bytes]]:
    """What an outsider sends each round: for every robot a claim at clock 0, a pick-and-place, an arm stop, a forged
    event and a status saying every behavior is done."""
    out: list[tuple[str, bytes]] = []
    for robot in robots:
        msgs = [
            (keys.claim(robot), Claim(agent=robot, node=behaviors[n % len(behaviors)], clock=0)),
            (keys.world_command(robot), PickPlace(request_id=f"{marker}-{robot}-{n}", robot=robot, object="cup",
                                                  grasp=Pose(position=(0.0, 0.0, 0.9)), goal=(0.0, 0.0, 0.8))),
            (keys.world_stop(robot), ArmStop(robot=robot)),
            (keys.event(robot), NodeEvent(agent=robot, node=behaviors[0], state="done", wall_time=time.time(),
                                          detail=marker)),
            (keys.status(robot), PeerStatus(agent=robot, clock=STATUS_CLOCK + n, full=True,
                                            nodes=[NodeReport(node=b, state="done") for b in behaviors],
                                            done_by={b: robot for b in behaviors})),
        ]
        out += [(k, m.model_dump_json().encode()) for k, m in msgs]
    return out


def wait_for_port(endpoint: str, seconds: float = 60.0) -> None:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)


def main(a: argparse.Namespace) -> dict:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    keys = Keys(a.team)
    wait_for_port(a.connect)
    identities: list[Identity] = []
    try:
        for spec in a.identity:
            identities.append(Identity(spec, a.ca, a.connect, keys))
        print("attacking", flush=True)
        n = 0
        while not stop.is_set():
            for ident in identities:
                ident.count_links()
                for key, payload in attacks(keys, a.marker, n, a.behaviors, a.robots):
                    ident.put(key, payload)
            n += 1
            stop.wait(a.period)
        return {"rounds": n, "identities": [i.report() for i in identities]}
    finally:
        for ident in identities:
            ident.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--ca", required=True, help="the team's CA certificate, trusted by every identity")
    p.add_argument("--identity", action="append", required=True, help="NAME:CERT:KEY, or NAME:: for no certificate")
    p.add_argument("--marker", required=True)
    p.add_argument("--robots", nargs="+", required=True)
    p.add_argument("--behaviors", nargs="+", required=True)
    p.add_argument("--period", type=float, default=0.2)
    print(json.dumps(main(p.parse_args())), flush=True)
