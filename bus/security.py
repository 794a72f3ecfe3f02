"""Team membership on the bus: a test CA, one certificate per member, and the Zenoh TLS and access-control config.

A member is every process of a scenario's team: each robot, each person, each robot's grasp module
(``grasp-NAME``), the world server (``world``), the launcher and recorder (``launcher``, on one machine also the
team's router) and a standalone router (``router``); the two routers relay everyone's traffic, so they may carry any
of the team's keys. Its certificate carries its name as common name; Zenoh's access control matches that name against
rules that let each member put only on its own keys and receive only what it reads. A process without a
certificate from the team's CA cannot open a link at all; one with a team certificate for a name that is not a
member opens a link that carries nothing.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from pathlib import Path
from typing import Literal

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from pydantic import BaseModel, ConfigDict, Field

from bus.keys import Keys

Role = Literal["robot", "human", "grasp", "world", "launcher", "router"]
ROSTER_FILE = "members.json"
CA_NAME = "ca"
LOCAL_HOSTS = ("localhost", "127.0.0.1")
RELAYS: tuple[Role, ...] = ("launcher", "router")
ALL_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]


class Member(BaseModel):
    """One process's identity: its certificate common name, what it is, and the robot a grasp module serves."""

    model_config = ConfigDict(frozen=True)

    name: str = Field(pattern=r"^[A-Za-z0-9_.:-]+$")
    role: Role
    robot: str | None = None


class Roster(BaseModel):
    """Every member of one scenario's team; written beside the certificates so a router needs no scenario."""

    model_config = ConfigDict(frozen=True)

    scenario: str
    members: tuple[Member, ...]

    def names(self) -> list[str]:
        return [m.name for m in self.members]

    def get(self, name: str) -> Member:
        for m in self.members:
            if m.name == name:
                return m
        raise KeyError(f"{name!r} is not a member of {self.scenario} (members: {', '.join(self.names())})")


def grasp_member(robot: str) -> str:
    """The member name a robot's grasp module declares on the bus."""
    return f"grasp-{robot}"


def roster_of(scenario_name: str, robots: list[str], humans: list[str]) -> Roster:
    """The members of a team with these robots and people."""
    members = [Member(name=r, role="robot") for r in robots]
    members += [Member(name=h, role="human") for h in humans]
    members += [Member(name=grasp_member(r), role="grasp", robot=r) for r in robots]
    services: tuple[Role, ...] = ("world", "launcher", "router")
    members += [Member(name=n, role=n) for n in services]
    names = [m.name for m in members]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"member names used twice: {clash}")
    return Roster(scenario=scenario_name, members=tuple(members))


# ---------------------------------------------------------------------------------------------- certificates
class Issued(BaseModel):
    """A certificate and its private key, PEM-encoded."""

    model_config = ConfigDict(frozen=True)

    name: str
    cert_pem: bytes
    key_pem: bytes


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _usage(signs_certificates: bool) -> x509.KeyUsage:
    return x509.KeyUsage(digital_signature=True, key_cert_sign=signs_certificates, crl_sign=signs_certificates,
                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                         key_agreement=False, encipher_only=False, decipher_only=False)


def _validity(days: int) -> tuple[dt.datetime, dt.datetime]:
    now = dt.datetime.now(dt.UTC)
    return now - dt.timedelta(hours=1), now + dt.timedelta(days=days)


def make_ca(common_name: str = "hrteam test CA", days: int = 365) -> Issued:
    """A self-signed certificate authority for one team (a test CA: its key is kept unencrypted)."""
    key = _key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    start, end = _validity(days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject).issuer_name(subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(signs_certificates=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Issued(name=CA_NAME, cert_pem=cert.public_bytes(serialization.Encoding.PEM), key_pem=_key_pem(key))


def _alt_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def issue(ca: Issued, name: str, hosts: tuple[str, ...] = (), days: int = 365) -> Issued:
    """A certificate for member ``name`` (its common name) signed by ``ca``, valid for loopback and ``hosts``, usable
    both to listen (server) and to connect (client), since any member may do either."""
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    ca_key = serialization.load_pem_private_key(ca.key_pem, password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ValueError("the CA key is not an EC key")
    key = _key()
    start, end = _validity(days)
    alt = [_alt_name(h) for h in dict.fromkeys((*LOCAL_HOSTS, *hosts))]
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(signs_certificates=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                       critical=False)
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    return Issued(name=name, cert_pem=cert.public_bytes(serialization.Encoding.PEM), key_pem=_key_pem(key))


def common_name(cert_pem: bytes) -> str:
    """The common name a certificate carries (what Zenoh's access control matches)."""
    attrs = x509.load_pem_x509_certificate(cert_pem).subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def _write(path: Path, data: bytes, private: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600 if private else 0o644)


def write_issued(out: Path, issued: Issued) -> None:
    """Write ``NAME.pem`` and ``NAME.key`` (the key readable by its owner only)."""
    _write(out / f"{issued.name}.pem", issued.cert_pem, private=False)
    _write(out / f"{issued.name}.key", issued.key_pem, private=True)


def load_ca(out: Path) -> Issued | None:
    """The CA already in ``out``, if both its certificate and key are there."""
    cert, key = out / f"{CA_NAME}.pem", out / f"{CA_NAME}.key"
    if not (cert.exists() and key.exists()):
        return None
    return Issued(name=CA_NAME, cert_pem=cert.read_bytes(), key_pem=key.read_bytes())


def make_team_certs(out: Path, roster: Roster, hosts: tuple[str, ...] = (), days: int = 365) -> list[Path]:
    """Write the CA (reused if ``out`` already holds one, so reissuing with more hosts keeps old certificates
    trusted), one certificate and key per member, and the roster into ``out``; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    ca = load_ca(out)
    if ca is None:
        ca = make_ca(f"hrteam test CA ({roster.scenario})", days)
        write_issued(out, ca)
    written = [out / f"{CA_NAME}.pem", out / f"{CA_NAME}.key"]
    for member in roster.members:
        write_issued(out, issue(ca, member.name, hosts, days))
        written += [out / f"{member.name}.pem", out / f"{member.name}.key"]
    (out / ROSTER_FILE).write_text(roster.model_dump_json(indent=2) + "\n", encoding="utf-8")
    return written + [out / ROSTER_FILE]


def load_roster(certs: Path) -> Roster:
    """The roster ``hrteam certs`` wrote beside the certificates."""
    path = certs / ROSTER_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path}: no roster; make the directory with `hrteam certs SCENARIO --out {certs}`")
    return Roster.model_validate_json(path.read_text(encoding="utf-8"))


# ---------------------------------------------------------------------------------------------- permissions
class Grants(BaseModel):
    """What one member may do on the bus, as key expressions: put on ``writes``, subscribe to ``reads``."""

    model_config = ConfigDict(frozen=True)

    writes: tuple[str, ...]
    reads: tuple[str, ...]
    token: str


def grants(member: Member, keys: Keys) -> Grants:
    """The keys a member publishes and reads, from the processes' own use of ``bus.keys`` (a relay may do anything
    on the team's keys: every other member's traffic passes through it)."""
    k, me = keys, member.name
    alive = (k.alive_all(),)
    if member.role == "robot":
        return Grants(
            writes=(k.status(me), k.claim(me), k.claim_replies_from(me), k.event(me), k.intent(me),
                    k.world_command(me), k.world_stop(me), k.questions(), k.answer(me)),
            reads=(k.world_state(), k.world_reply(me), k.grasp_scores_all(), k.answer(me), k.claims(),
                   k.claim_replies_to(me), k.statuses(), *alive),
            token=k.alive(me))
    if member.role == "human":
        return Grants(
            writes=(k.world_hand(me), k.truth(me), k.answers(), k.person_prompt(me)),
            reads=(k.world_state(), k.world_hand_reply(me), k.statuses(), k.question(me), k.person_input(me), *alive),
            token=k.alive(me))
    if member.role == "grasp":
        robot = member.robot or me.removeprefix("grasp-")
        return Grants(writes=(k.grasp_scores(robot),), reads=(k.world_state(), k.camera(robot), *alive),
                      token=k.alive(me))
    if member.role == "world":
        return Grants(
            writes=(k.world_state(), k.world_replies(), k.world_hand_replies()),
            reads=(k.world_commands(), k.world_hands(), k.world_stops(), k.grasp_scores_all(), *alive),
            token=k.alive(me))
    return Grants(writes=(k.everything(),), reads=(k.everything(),), token=k.alive(me))


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: tuple[str, ...]) -> dict:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": list(key_exprs)}


def access_control(roster: Roster, team: str) -> dict:
    """Zenoh ``access_control`` for every member's sessions: deny by default; per member (matched by certificate
    common name) allow what arrives from it (``ingress``) only on the keys it writes or reads, and what is sent to it
    (``egress``) only on the keys it reads, plus every member's subscriber declarations (key expressions, no data),
    without which a peer that filters at the writer would never send what it writes."""
    keys = Keys(team)
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for member in roster.members:
        g = grants(member, keys)
        me = member.name
        own = [
            _rule(f"{me}-writes", ["put", "delete"], "ingress", g.writes),
            _rule(f"{me}-token", ["liveliness_token"], "ingress", (g.token,)),
            _rule(f"{me}-subscribes", ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                  "ingress", g.reads),
            _rule(f"{me}-receives", ["put", "delete", "liveliness_token", "reply"], "egress", g.reads),
            _rule(f"{me}-learns", ["declare_subscriber"], "egress", (keys.everything(),)),
        ]
        if member.role in RELAYS:
            own = [_rule(f"{me}-relays-{flow}", ALL_MESSAGES, flow, g.writes) for flow in ("ingress", "egress")]
        rules += own
        subjects.append({"id": me, "cert_common_names": [me]})
        policies.append({"id": me, "rules": [r["id"] for r in own], "subjects": [me]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


# ---------------------------------------------------------------------------------------------- one session
class MemberTls(BaseModel):
    """How one member's session joins a TLS team: its certificate directory and name, the team and its roster."""

    model_config = ConfigDict(frozen=True)

    certs: Path
    member: str
    team: str
    roster: Roster

    @classmethod
    def load(cls, certs: Path, member: str, team: str) -> MemberTls:
        """Check that ``certs`` holds the CA, this member's certificate and key, and a roster naming it."""
        roster = load_roster(certs)
        roster.get(member)
        Keys(team)
        for f in (certs / f"{CA_NAME}.pem", certs / f"{member}.pem", certs / f"{member}.key"):
            if not f.exists():
                raise FileNotFoundError(f"{f}: missing; make it with `hrteam certs {roster.scenario} --out {certs}`")
        return cls(certs=certs.resolve(), member=member, team=team, roster=roster)

    def tls_link(self) -> dict:
        """``transport/link/tls``: mutual TLS with this member's certificate on both listening and connecting links."""
        cert, key = str(self.certs / f"{self.member}.pem"), str(self.certs / f"{self.member}.key")
        return {
            "root_ca_certificate": str(self.certs / f"{CA_NAME}.pem"),
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key,
            "enable_mtls": True, "verify_name_on_connect": True,
        }

    def fragment(self) -> dict[str, object]:
        """Zenoh config paths and values for this member: the TLS link and the team's access control."""
        return {"transport/link/tls": self.tls_link(), "access_control": access_control(self.roster, self.team)}

    @staticmethod
    def endpoints(endpoints: list[str]) -> list[str]:
        """The same endpoints over TLS: plain tcp would bypass the certificates."""
        return [tls_endpoint(e) for e in endpoints]


def tls_endpoint(endpoint: str) -> str:
    """The same endpoint over TLS (``tcp/H:P`` becomes ``tls/H:P``; others are kept)."""
    return "tls/" + endpoint.removeprefix("tcp/") if endpoint.startswith("tcp/") else endpoint
