"""Zenoh session configuration: peer, client or router mode with explicit endpoints, multicast scouting off by
default."""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import zenoh

from bus.faults import FaultPlan

if TYPE_CHECKING:
    from bus.security import MemberTls

Mode = Literal["peer", "client", "router"]
CONNECT_WAIT_WALL_S = 15.0  # how long a client waits for its router to listen (processes start in any order)
CONNECT_RETRY_WALL_S = (0.1, 1.0)  # first and longest pause between a client's attempts


@dataclass(frozen=True)
class BusConfig:
    """How one process joins the bus (with neither listen nor connect it listens on a free loopback port), and
    the faults to inject into what it publishes; with ``tls`` every tcp endpoint becomes tls, links need a team
    certificate and the team's access-control rules apply."""

    mode: Mode = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast: bool = False
    lease_ms: int = 2000
    extra: dict = field(default_factory=dict)
    faults: FaultPlan = FaultPlan()
    tls: MemberTls | None = None

    def to_zenoh(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        listen = list(self.listen) or ([] if self.mode == "client" else ["tcp/127.0.0.1:0"])
        connect = list(self.connect)
        if self.tls is not None:
            listen, connect = self.tls.endpoints(listen), self.tls.endpoints(connect)
            for key, value in self.tls.fragment().items():
                conf.insert_json5(key, json.dumps(value))
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", json.dumps(listen))
        conf.insert_json5("connect/endpoints", json.dumps(connect))
        if self.mode == "client":
            first, longest = CONNECT_RETRY_WALL_S
            conf.insert_json5("connect/timeout_ms", json.dumps(int(CONNECT_WAIT_WALL_S * 1000)))
            conf.insert_json5("connect/retry", json.dumps({
                "period_init_ms": int(first * 1000), "period_max_ms": int(longest * 1000),
                "period_increase_factor": 2}))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        conf.insert_json5("scouting/gossip/enabled", json.dumps(self.multicast))
        conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        conf.insert_json5("transport/link/tx/keep_alive", json.dumps(4))
        for key, value in self.extra.items():
            conf.insert_json5(key, json.dumps(value))
        return conf


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that nothing listens on right now (for tests and the one-machine launcher)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{port if port is not None else free_port()}"
