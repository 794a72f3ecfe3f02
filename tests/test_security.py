"""Team certificates and the Zenoh TLS and access-control fragment: what `hrteam certs` writes, what each member may
do, and (on loopback) that the router enforces it."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from cryptography import x509

from bus.config import BusConfig, Mode, free_port
from bus.keys import Keys
from bus.security import (
    MemberTls,
    access_control,
    common_name,
    grants,
    issue,
    load_ca,
    make_ca,
    make_team_certs,
    roster_of,
    tls_endpoint,
    write_issued,
)

ROOT = Path(__file__).resolve().parent.parent
ROSTER = roster_of("two-robots", ["pr2", "baxter"], ["human"])


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    make_team_certs(out, ROSTER, hosts=("10.200.0.2", "robot-host"))
    return out


def test_roster_names_every_process_of_the_team() -> None:
    assert ROSTER.names() == ["pr2", "baxter", "human", "grasp-pr2", "grasp-baxter", "world", "launcher", "router"]
    assert ROSTER.get("grasp-pr2").robot == "pr2"
    with pytest.raises(KeyError, match="mallory"):
        ROSTER.get("mallory")
    with pytest.raises(ValueError, match="world"):
        roster_of("bad", ["world"], [])


def test_every_member_gets_a_certificate_with_its_name_signed_by_the_ca(certs: Path) -> None:
    ca = x509.load_pem_x509_certificate((certs / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name in ROSTER.names():
        pem = (certs / f"{name}.pem").read_bytes()
        cert = x509.load_pem_x509_certificate(pem)
        assert common_name(pem) == name
        cert.verify_directly_issued_by(ca)
        alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert alt.get_values_for_type(x509.DNSName) == ["localhost", "robot-host"]
        assert [str(ip) for ip in alt.get_values_for_type(x509.IPAddress)] == ["127.0.0.1", "10.200.0.2"]
        assert stat.S_IMODE((certs / f"{name}.key").stat().st_mode) == 0o600
    assert stat.S_IMODE((certs / "ca.key").stat().st_mode) == 0o600
    assert json.loads((certs / "members.json").read_text())["scenario"] == "two-robots"


def test_reissuing_keeps_the_ca(tmp_path: Path) -> None:
    make_team_certs(tmp_path, ROSTER)
    ca_before = (tmp_path / "ca.pem").read_bytes()
    pr2_before = (tmp_path / "pr2.pem").read_bytes()
    make_team_certs(tmp_path, ROSTER, hosts=("other-host",))
    assert (tmp_path / "ca.pem").read_bytes() == ca_before
    assert (tmp_path / "pr2.pem").read_bytes() != pr2_before
    x509.load_pem_x509_certificate((tmp_path / "pr2.pem").read_bytes()).verify_directly_issued_by(
        x509.load_pem_x509_certificate(ca_before))


def test_each_member_writes_only_its_own_keys() -> None:
    k = Keys("t")
    pr2 = grants(ROSTER.get("pr2"), k)
    assert {k.claim("pr2"), k.world_command("pr2"), k.world_stop("pr2"), k.status("pr2")} <= set(pr2.writes)
    assert not {k.claim("baxter"), k.world_command("baxter"), k.world_commands(), k.claims()} & set(pr2.writes)
    assert {k.claims(), k.world_reply("pr2")} <= set(pr2.reads) and k.truths() not in pr2.reads
    grasp = grants(ROSTER.get("grasp-pr2"), k)
    assert grasp.writes == (k.grasp_scores("pr2"),) and k.camera("pr2") in grasp.reads
    world = grants(ROSTER.get("world"), k)
    assert k.world_commands() in world.reads and not any("/peer/" in w for w in world.writes)
    human = grants(ROSTER.get("human"), k)
    assert k.world_hand("human") in human.writes and not any("/command/" in w or "/claim/" in w for w in human.writes)
    assert grants(ROSTER.get("router"), k).writes == (k.everything(),)


def test_access_control_denies_by_default_and_names_only_members() -> None:
    acl = access_control(ROSTER, "t")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert sorted(cn for s in acl["subjects"] for cn in s["cert_common_names"]) == sorted(ROSTER.names())
    rules = {r["id"]: r for r in acl["rules"]}
    assert all(r["permission"] == "allow" for r in rules.values())
    assert all(k.startswith("hrteam/t/") for r in rules.values() for k in r["key_exprs"])
    for policy in acl["policies"]:
        assert all(rid.startswith(policy["subjects"][0] + "-") for rid in policy["rules"])
    writes = rules["pr2-writes"]
    assert writes["flows"] == ["ingress"] and set(writes["messages"]) == {"put", "delete"}
    assert "hrteam/t/peer/claim/pr2" in writes["key_exprs"] and "hrteam/t/peer/claim/baxter" not in writes["key_exprs"]


def test_member_config_turns_tcp_into_mutual_tls(certs: Path) -> None:
    tls = MemberTls.load(certs, "pr2", "t")
    conf = BusConfig(mode="peer", listen=("tcp/0.0.0.0:7447",), connect=("tcp/10.200.0.1:7447",), tls=tls).to_zenoh()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/0.0.0.0:7447"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/10.200.0.1:7447"]
    link = json.loads(conf.get_json("transport/link/tls"))
    assert link["enable_mtls"] is True and link["connect_certificate"].endswith("pr2.pem")
    assert link["root_ca_certificate"].endswith("ca.pem")
    assert json.loads(conf.get_json("access_control/default_permission")) == "deny"
    assert json.loads(BusConfig(tls=tls).to_zenoh().get_json("listen/endpoints")) == ["tls/127.0.0.1:0"]
    assert tls_endpoint("udp/1.2.3.4:5") == "udp/1.2.3.4:5"
    with pytest.raises(KeyError):
        MemberTls.load(certs, "mallory", "t")


class Heard:
    """What one session's subscriber received, by key and payload."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[str, bytes]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self) -> set[bytes]:
        with self.lock:
            return {p for _, p in self.items}


def _outsider_config(endpoint: str, ca: Path, cert: Path, key: Path) -> zenoh.Config:
    conf = zenoh.Config()
    for path, value in (("mode", "peer"), ("listen/endpoints", []), ("connect/endpoints", [endpoint]),
                        ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False),
                        ("transport/link/tls", {"root_ca_certificate": str(ca), "enable_mtls": True,
                                                "connect_certificate": str(cert), "connect_private_key": str(key)})):
        conf.insert_json5(path, json.dumps(value))
    return conf


@pytest.fixture
def sessions() -> Iterator[list[zenoh.Session]]:
    opened: list[zenoh.Session] = []
    try:
        yield opened
    finally:
        for s in reversed(opened):
            s.close()


@pytest.mark.timeout(60)
def test_router_passes_members_and_refuses_outsiders(certs: Path, tmp_path: Path,
                                                     sessions: list[zenoh.Session]) -> None:
    team, k = "acl", Keys("acl")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    team_ca = load_ca(certs)
    assert team_ca is not None
    write_issued(tmp_path, issue(team_ca, "mallory"))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    write_issued(foreign, issue(make_ca("another CA"), "pr2"))

    def member(name: str, mode: Mode = "client") -> zenoh.Session:
        cfg = BusConfig(mode=mode, listen=(endpoint,) if mode == "router" else (),
                        connect=() if mode == "router" else (endpoint,), tls=MemberTls.load(certs, name, team))
        sessions.append(zenoh.open(cfg.to_zenoh()))
        return sessions[-1]

    member("launcher", "router")
    pr2, baxter, world = member("pr2"), member("baxter"), member("world")
    mallory = zenoh.open(_outsider_config(endpoint, certs / "ca.pem", tmp_path / "mallory.pem",
                                          tmp_path / "mallory.key"))
    sessions.append(mallory)
    impostor = zenoh.open(_outsider_config(endpoint, certs / "ca.pem", foreign / "pr2.pem", foreign / "pr2.key"))
    sessions.append(impostor)
    at_baxter, at_world, at_mallory = Heard(), Heard(), Heard()
    entities = [baxter.declare_subscriber(k.claims(), at_baxter),
                world.declare_subscriber(k.world_commands(), at_world),
                mallory.declare_subscriber(k.claims(), at_mallory),
                mallory.declare_subscriber(k.everything(), at_mallory)]
    try:
        time.sleep(0.5)
        remote = zenoh.Locality.REMOTE
        deadline = time.monotonic() + 10
        while b"pr2 claims" not in at_baxter.payloads() and time.monotonic() < deadline:
            pr2.put(k.claim("pr2"), b"pr2 claims", allowed_destination=remote)
            pr2.put(k.claim("baxter"), b"pr2 claims as baxter", allowed_destination=remote)
            pr2.put(k.world_command("pr2"), b"pr2 commands", allowed_destination=remote)
            pr2.put(k.world_command("baxter"), b"pr2 commands baxter", allowed_destination=remote)
            for outsider in (mallory, impostor):
                outsider.put(k.claim("pr2"), b"outsider claims", allowed_destination=remote)
                outsider.put(k.world_command("pr2"), b"outsider commands", allowed_destination=remote)
            time.sleep(0.1)
        time.sleep(0.3)
        assert b"pr2 claims" in at_baxter.payloads() and b"pr2 commands" in at_world.payloads()
        assert at_baxter.payloads() == {b"pr2 claims"} and at_world.payloads() == {b"pr2 commands"}
        assert at_mallory.items == []
        assert len(list(mallory.info.routers_zid())) == 1, "a team-CA certificate links; access control refuses"
        assert list(impostor.info.routers_zid()) == [] and list(impostor.info.peers_zid()) == []
    finally:
        for e in entities:
            e.undeclare()


@pytest.mark.timeout(60)
def test_peers_without_a_router_enforce_it_too(certs: Path, tmp_path: Path, sessions: list[zenoh.Session]) -> None:
    team, k = "p2p", Keys("p2p")
    port = free_port()
    team_ca = load_ca(certs)
    assert team_ca is not None
    write_issued(tmp_path, issue(team_ca, "mallory"))
    sessions.append(zenoh.open(BusConfig(listen=(f"tcp/127.0.0.1:{port}",), tls=MemberTls.load(certs, "world", team))
                               .to_zenoh()))
    world = sessions[-1]
    sessions.append(zenoh.open(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), tls=MemberTls.load(certs, "pr2", team))
                               .to_zenoh()))
    pr2 = sessions[-1]
    sessions.append(zenoh.open(_outsider_config(f"tls/127.0.0.1:{port}", certs / "ca.pem", tmp_path / "mallory.pem",
                                                tmp_path / "mallory.key")))
    mallory = sessions[-1]
    at_world = Heard()
    sub = world.declare_subscriber(k.world_commands(), at_world)  # a wildcard: pr2 must learn of it to send
    try:
        deadline = time.monotonic() + 10
        while b"pr2 commands" not in at_world.payloads() and time.monotonic() < deadline:
            pr2.put(k.world_command("pr2"), b"pr2 commands")
            mallory.put(k.world_command("pr2"), b"outsider commands")
            time.sleep(0.1)
        time.sleep(0.3)
        assert at_world.payloads() == {b"pr2 commands"}
    finally:
        sub.undeclare()


def test_certs_command_writes_the_directory_and_processes_check_it(tmp_path: Path) -> None:
    out = tmp_path / "c"
    r = subprocess.run([sys.executable, "-m", "cli", "certs", "multi-robot-1", "--out", str(out), "--host", "10.0.0.7"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} >= {"ca.pem", "ca.key", "pr2.pem", "pr2.key", "grasp-baxter.pem",
                                               "world.key", "launcher.pem", "router.pem", "members.json"}
    bad = subprocess.run([sys.executable, "-m", "cli", "robot", "pr2", "multi-robot-1", "--tls",
                          str(tmp_path / "none")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--tls" in bad.stderr and "Traceback" not in bad.stderr
    other = subprocess.run([sys.executable, "-m", "cli", "run", "human-robot", "--tls", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert other.returncode == 2 and "human" in other.stderr and "Traceback" not in other.stderr
