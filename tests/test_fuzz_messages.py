"""Hostile input on the bus: random bytes, random JSON, mutated, truncated and oversized payloads against every
message schema and every decoder the processes subscribe with, ``Bus._decode`` itself, and the handlers behind it.

A decoder may only return a valid message or raise what ``Bus._decode`` drops (``ValueError``, pydantic's
``ValidationError``); whatever it accepts must survive the handlers that receive it and leave the receiving
teammate's own messages valid on the wire. Every run replays the same inputs (derandomized, no example database).
"""

from __future__ import annotations

import asyncio
import copy
import json
import logging
import math
import re
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import bus.messages as messages
from agents.peer import PeerProtocol, apply_status
from agents.recorder import Recorder
from agents.robot import RobotTeammate, TaskImpossible
from agents.tree import TaskTree
from bus.config import BusConfig
from bus.messages import (
    ArmStop,
    CameraHeader,
    Claim,
    ClaimReply,
    DialogAnswer,
    EffectorState,
    GraspScores,
    HandCommand,
    HandResult,
    HandSample,
    HumanTruth,
    IntentEvent,
    Message,
    NodeEvent,
    NodeReport,
    ObjectGrasp,
    OpenQuestion,
    PeerStatus,
    PersonInput,
    PersonPrompt,
    PickPlace,
    PickPlaceResult,
    Pose,
    Question,
    WorldState,
    decode_frame,
    encode_frame,
)
from bus.session import MAX_PAYLOAD, Bus
from scenarios.schema import Scenario, load_scenario, resolve
from tests.doc_paths import at, container_at, paths, put

if TYPE_CHECKING:
    from world.server import WorldServer

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent
DROPPED = (ValidationError, ValueError)
R = TypeVar("R")
# A process's handler for one message class, looked up by that class: a table over several classes can only say
# its message argument as Any.
Handler = Callable[[Any, str], None]
TEAM = load_scenario(resolve("multi-robot-1"))
PEOPLE = load_scenario(resolve("human-robot"))


def fuzz(examples: int, shrink: bool = True) -> settings:
    """Deterministic, deadline-free hypothesis settings: CI replays exactly the same inputs every run."""
    return settings(
        max_examples=examples, deadline=None, derandomize=True, database=None,
        phases=tuple(Phase) if shrink else (Phase.explicit, Phase.generate),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# ---------------------------------------------------------------------------------------------- valid samples
P = Pose(position=(0.1, -0.2, 0.7), orientation=(0.0, 0.0, 0.3826834, 0.9238795))
IDENTITY = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
# pybullet's projection for a 60 degree, 4:3 camera with clip planes 0.05 and 3 m (column-major).
PROJECTION = [1.299, 0.0, 0.0, 0.0, 0.0, 1.732, 0.0, 0.0, 0.0, 0.0, -1.034, -1.0, 0.0, 0.0, -0.1017, 0.0]
HEADER = CameraHeader(
    robot="pr2", seq=4, sim_time=2.5, wall_time=1.7e9, width=4, height=3, view_matrix=IDENTITY,
    proj_matrix=PROJECTION, near=0.05, far=3.0, camera=P, base=P, labels={"3": "cup", "4": "sugar"},
)
GRASP = ObjectGrasp(
    object="cup", score=71.0, raw_score=80.0, grasp=P, candidates=120, reachable=True, orientation_ok=True,
    position=(0.1, -0.2, 0.67),
)
SAMPLES: dict[type[Message], Message] = {
    Pose: P,
    EffectorState: EffectorState(pose=P, busy=True),
    HandSample: HandSample(t=1.5, position=(0.8, 0.0, 0.75)),
    WorldState: WorldState(
        seq=3, sim_time=1.5, objects={"cup": P}, effectors={"pr2": EffectorState(pose=P)}, hands={"human": P},
        hand_track={"human": [HandSample(t=1.4, position=(0.8, 0.0, 0.75)),
                              HandSample(t=1.5, position=(0.7, 0.0, 0.75))]},
    ),
    PickPlace: PickPlace(request_id="pr2-1", robot="pr2", object="cup", grasp=P, goal=(0.3, 0.14, 0.67)),
    PickPlaceResult: PickPlaceResult(
        request_id="pr2-1", robot="pr2", object="cup", outcome="placed", detail="at goal", object_pose=P,
        sim_duration=4.2,
    ),
    NodeReport: NodeReport(node="PLACE-cup", state="working", activation_level=0.5, activation_potential=3.0),
    PeerStatus: PeerStatus(
        agent="pr2", clock=7, full=True, nodes=[NodeReport(node="PLACE-cup", state="working")],
        done_by={"PLACE-sugar": "baxter"},
    ),
    Claim: Claim(agent="pr2", node="PLACE-cup", clock=8),
    ClaimReply: ClaimReply(
        agent="baxter", to="pr2", node="PLACE-cup", clock=9, claim_clock=8, granted=False, reason="earlier-claim",
    ),
    ArmStop: ArmStop(robot="pr2", request_id="pr2-1"),
    HandCommand: HandCommand(
        request_id="human-1", human="human", action="move", path=[(0.8, 0.0, 0.75), (0.5, 0.1, 0.7)], duration=1.2,
    ),
    HandResult: HandResult(request_id="human-1", human="human", action="grasp", ok=True, hand=P),
    HumanTruth: HumanTruth(
        human="human", node="PLACE-cup", object="cup", state="reaching", wall_time=1.7e9, sim_time=3.0,
    ),
    IntentEvent: IntentEvent(
        robot="pr2", human="human", object="cup", node="PLACE-cup", confidence=0.8, wall_time=1.7e9, sim_time=3.1,
    ),
    Question: Question(id="pr2-q1", robot="pr2", human="human", node="PLACE-cup", object="cup", wall_time=1.7e9),
    DialogAnswer: DialogAnswer(
        id="pr2-q1", human="human", robot="pr2", node="PLACE-cup", decision="concede", wall_time=1.7e9,
    ),
    NodeEvent: NodeEvent(
        agent="pr2/model:human", node="PLACE-cup", state="done", wall_time=1.7e9, by="human", detail="placed",
    ),
    ObjectGrasp: GRASP,
    GraspScores: GraspScores(robot="pr2", seq=2, frame_seq=4, sim_time=3.0, latency_ms=40.0, objects={"cup": GRASP}),
    CameraHeader: HEADER,
    OpenQuestion: OpenQuestion(id="pr2-q1", robot="pr2", node="PLACE-cup", object="cup", asked_sim=3.5, timeout_s=8.0),
    PersonPrompt: PersonPrompt(
        human="human", seq=3, wall_time=1.7e9, sim_time=3.6, choosing=True, choices=["PLACE-cup", "PLACE-sugar"],
        contested={"PLACE-cup": "pr2"}, note="you reach for the cup",
        question=OpenQuestion(id="pr2-q1", robot="pr2", node="PLACE-cup", object="cup", asked_sim=3.5, timeout_s=8.0),
    ),
    PersonInput: PersonInput(human="human", question="pr2-q1", decision="continue", wall_time=1.7e9),
}
MODELS: list[type[Message]] = sorted(
    (v for v in vars(messages).values() if isinstance(v, type) and issubclass(v, Message) and v is not Message),
    key=lambda m: m.__name__,
)
FRAME_BODY = bytes(8 * HEADER.width * HEADER.height)
FRAME = encode_frame(HEADER, np.full((3, 4), 0.7, np.float32), np.full((3, 4), 3, np.int32))
DECODERS: dict[str, Callable[[bytes], object]] = {m.__name__: m.model_validate_json for m in MODELS}
DECODERS["decode_frame"] = decode_frame


def sample_payload(name: str) -> bytes:
    return FRAME if name == "decode_frame" else SAMPLES[getattr(messages, name)].model_dump_json().encode()


def frame_of(header_json: bytes, body: bytes = FRAME_BODY) -> bytes:
    """A camera-frame payload around arbitrary header bytes."""
    return struct.pack("<I", len(header_json)) + header_json + body


# ---------------------------------------------------------------------------------------------- judging outcomes
def outcome(decode: Callable[[bytes], R], payload: bytes) -> R | None:
    """What a decoder makes of ``payload``: the message, or None when it raised what ``Bus._decode`` drops.
    Anything else it raises propagates and fails the test."""
    try:
        return decode(payload)
    except DROPPED:
        return None


def floats_in(value: object) -> Iterator[float]:
    if isinstance(value, float):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from floats_in(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from floats_in(v)


def assert_sound(result: object) -> None:
    """An accepted message is finite everywhere and survives its own wire form unchanged."""
    if isinstance(result, tuple):
        header, depth, seg = result
        assert depth.shape == seg.shape == (header.height, header.width)
        assert depth.dtype == np.float32 and seg.dtype == np.int32
        assert header.far > header.near
        result = header
    assert isinstance(result, Message)
    assert all(math.isfinite(f) for f in floats_in(result.model_dump())), result
    assert type(result).model_validate_json(result.model_dump_json()) == result


# ---------------------------------------------------------------------------------------------- JSON strategies
@dataclass(frozen=True)
class Raw:
    """A JSON token ``json.dumps`` will not write (huge integers, NaN spellings, deep nesting), spliced in as text."""

    text: str


RAW_TOKENS = [
    "9" * 4300, "-" + "9" * 4300, "9" * 5000, "1e999", "-1e999", "NaN", "Infinity", "-Infinity", "1e-400",
    "1" + "0" * 400 + ".5", "-0", "[" * 300 + "]" * 300, '{"a":' * 300 + "0" + "}" * 300,
]


def dumps(doc: object) -> bytes:
    """JSON bytes of ``doc`` with every ``Raw`` token spliced in verbatim (NaN and Infinity written as such)."""
    raws: list[str] = []

    def swap(v: object) -> object:
        if isinstance(v, Raw):
            raws.append(v.text)
            return f"\x00raw{len(raws) - 1}\x00"
        if isinstance(v, dict):
            return {k: swap(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [swap(x) for x in v]
        return v

    text = json.dumps(swap(doc), allow_nan=True)
    for i, raw in enumerate(raws):
        text = text.replace(json.dumps(f"\x00raw{i}\x00"), raw, 1)
    return text.encode()


FIELD_NAMES = sorted({f for m in MODELS for f in m.model_fields})
KEYS = st.sampled_from(FIELD_NAMES) | st.text(max_size=10)
BIGGEST = sys.float_info.max
EXTREME_FLOATS = st.sampled_from([
    0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, BIGGEST, -BIGGEST,
    1e6, -1e6, 1e6 + 1, 1e7, float("nan"), float("inf"), -float("inf"),
])
EXTREME_INTS = st.sampled_from([-1, 0, 1, 2**31, 2**53 + 1, 2**62 + 1, 2**63 - 1, 2**63, 2**64, -(2**63) - 1, 10**100])
SCALARS = (
    st.none() | st.booleans() | st.integers() | EXTREME_INTS | st.floats() | EXTREME_FLOATS | st.text(max_size=12)
    | st.sampled_from(["", "x" * 65, "NaN", "1e999", "PLACE-cup", "pr2", "a/b", " ", "\u0000", "\U0001f600"])
    | st.sampled_from([Raw(t) for t in RAW_TOKENS])
)
JSON_VALUES = st.recursive(
    SCALARS, lambda kids: st.lists(kids, max_size=6) | st.dictionaries(KEYS, kids, max_size=6), max_leaves=20,
)
HOSTILE = (
    JSON_VALUES
    | st.builds(lambda n: "x" * n, st.sampled_from([65, 100_000]))
    | st.builds(lambda n, v: [copy.deepcopy(v) for _ in range(n)], st.sampled_from([17, 65, 4001]),
                st.sampled_from([0.0, [0.0, 0.0, 0.0], {"t": 0.0, "position": [0.0, 0.0, 0.0]}]))
)


def model_objects(model: type[Message]) -> st.SearchStrategy[dict]:
    """JSON objects over the model's own field names (some of them) with random values."""
    return st.fixed_dictionaries({}, optional={f: JSON_VALUES for f in model.model_fields})


def scaled(value: int | float) -> list[object]:
    """Numbers of the same kind as ``value`` just out of any sane range."""
    if isinstance(value, int):
        return [-value - 1, value + 2**63, value * 10**30, -(2**63), Raw("9" * 4300)]
    return [-value, value * 1e300, value + 1e6, 1e308, -1e308, 5e-324, float("nan")]


MAX_MUTATED = 200_000


@st.composite
def mutated(draw: st.DrawFn, doc: object) -> object:
    """A valid message's JSON with one to three fields deleted, retyped, out of range, huge, NaN or extra."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        if len(dumps(doc)) > MAX_MUTATED:
            break
        path = draw(st.sampled_from(paths(doc)))
        target = at(doc, path)
        op = draw(st.sampled_from(["delete", "replace", "extra", "grow", "scale"]))
        if op == "delete" and path:
            del container_at(doc, path[:-1])[path[-1]]
        elif op == "extra" and isinstance(target, dict):
            target[draw(KEYS)] = copy.deepcopy(draw(JSON_VALUES))
        elif op == "grow" and isinstance(target, (list, str)) and len(target) > 0:
            n = min(draw(st.sampled_from([2, 17, 65, 4001])), MAX_MUTATED // len(dumps(target)) + 2)
            grown = (target * (n // len(target) + 1))[: max(n, len(target) + 1)]
            doc = put(doc, path, grown if isinstance(grown, str) else copy.deepcopy(grown))
        elif op == "scale" and isinstance(target, (int, float)) and not isinstance(target, bool):
            doc = put(doc, path, draw(st.sampled_from(scaled(target))))
        else:
            doc = put(doc, path, copy.deepcopy(draw(HOSTILE)))
    return doc


def frame_around(header_doc: object) -> bytes:
    """A frame whose body fits the (possibly mutated) header's size when it names a small one, else the sample's."""
    body = FRAME_BODY
    if isinstance(header_doc, dict):
        w, h = header_doc.get("width"), header_doc.get("height")
        if type(w) is int and type(h) is int and 0 < w * h <= 10_000:
            body = bytes(8 * w * h)
    return frame_of(dumps(header_doc), body)


def wire_form(name: str) -> tuple[type[Message], object, Callable[[object], bytes]]:
    """The schema a decoder checks, its sample as a JSON document, and how a document becomes its payload."""
    if name == "decode_frame":
        return CameraHeader, json.loads(HEADER.model_dump_json()), frame_around
    model = getattr(messages, name)
    return model, json.loads(SAMPLES[model].model_dump_json()), dumps


def json_payloads(name: str) -> st.SearchStrategy[bytes]:
    model, _, wrap = wire_form(name)
    return (JSON_VALUES | model_objects(model)).map(wrap)


def mutated_payloads(name: str) -> st.SearchStrategy[bytes]:
    _, doc, wrap = wire_form(name)
    return mutated(doc).map(wrap)


def payloads_for(name: str) -> st.SearchStrategy[bytes]:
    """Every kind of hostile payload for one decoder: random bytes, random JSON, mutated and cut samples."""
    good = sample_payload(name)
    return st.one_of(
        st.binary(max_size=400), json_payloads(name), mutated_payloads(name),
        st.integers(0, len(good) - 1).map(lambda n: good[:n]),
    )


# ---------------------------------------------------------------------------------------------- coverage guards
def test_every_message_model_has_a_valid_sample() -> None:
    """A new message schema must be added here, so the fuzzers below cover it."""
    assert set(SAMPLES) == set(MODELS)
    for model, sample in SAMPLES.items():
        assert_sound(model.model_validate_json(sample.model_dump_json()))
    assert_sound(decode_frame(FRAME))


def test_every_raw_decoder_is_fuzzed() -> None:
    """Whatever a process passes to ``subscribe_raw`` is fuzzed here too."""
    call = re.compile(r"\.subscribe_raw\(\s*[^,]+,\s*([A-Za-z_][\w.]*)")
    packages = ("agents", "bus", "grasping", "perception", "world")
    sources = [ROOT / "cli.py", *(p for d in packages for p in (ROOT / d).glob("*.py"))]
    used = {name for path in sources for name in call.findall(path.read_text())}
    assert used, "no subscribe_raw call found: the scan is broken"
    assert used <= set(DECODERS), used


# ---------------------------------------------------------------------------------------------- (a)-(d) decoders
@pytest.mark.parametrize("name", list(DECODERS))
@fuzz(30)
@given(raw=st.binary(max_size=600) | st.builds(
    lambda n, rest: struct.pack("<I", n) + rest, st.integers(0, 2**32 - 1), st.binary(max_size=300),
))
def test_random_bytes(name: str, raw: bytes) -> None:
    result = outcome(DECODERS[name], raw)
    if result is not None:
        assert_sound(result)


@pytest.mark.parametrize("name", list(DECODERS))
@fuzz(30)
@given(data=st.data())
def test_random_json(name: str, data: st.DataObject) -> None:
    result = outcome(DECODERS[name], data.draw(json_payloads(name), label="payload"))
    if result is not None:
        assert_sound(result)


@pytest.mark.parametrize("name", list(DECODERS))
@fuzz(45)
@given(data=st.data())
def test_mutated_messages(name: str, data: st.DataObject) -> None:
    result = outcome(DECODERS[name], data.draw(mutated_payloads(name), label="payload"))
    if result is not None:
        assert_sound(result)


@pytest.mark.parametrize("name", list(DECODERS))
@fuzz(20)
@given(data=st.data())
def test_truncated_and_extended_payloads_are_rejected(name: str, data: st.DataObject) -> None:
    """A strict prefix of a valid payload, or one with bytes appended, is never a message."""
    good = sample_payload(name)
    assert outcome(DECODERS[name], good) is not None
    cut = data.draw(st.integers(0, len(good) - 1), label="cut")
    assert outcome(DECODERS[name], good[:cut]) is None
    tail = b"#" + data.draw(st.binary(max_size=64), label="tail")
    assert outcome(DECODERS[name], good + tail) is None
    if name == "decode_frame":
        n = data.draw(st.integers(0, 2**32 - 1).filter(lambda v: v != len(good) - 4 - len(FRAME_BODY)), label="length")
        assert outcome(decode_frame, struct.pack("<I", n) + good[4:]) is None


def test_oversized_payloads_are_dropped_unread() -> None:
    """Past ``MAX_PAYLOAD`` the decoder is never called and the message counts as dropped; at the limit it decodes."""
    bus = Bus(BusConfig(), "fuzz")
    calls: list[int] = []

    def decode(payload: bytes) -> Claim:
        calls.append(len(payload))
        return Claim.model_validate_json(payload)

    good = SAMPLES[Claim].model_dump_json().encode()
    assert bus._decode(decode, "Claim", "k", good + b" " * (MAX_PAYLOAD + 1 - len(good))) is None
    assert bus.dropped == 1 and calls == []
    assert bus._decode(decode, "Claim", "k", good + b" " * (MAX_PAYLOAD - len(good))) == SAMPLES[Claim]
    assert bus.dropped == 1 and calls == [MAX_PAYLOAD]
    huge = HEADER.model_copy(update={"width": 4096, "height": 4096})
    frame = frame_of(huge.model_dump_json().encode(), bytes(MAX_PAYLOAD))
    assert bus._decode(decode_frame, "decode_frame", "k", frame) is None and bus.dropped == 2


@pytest.mark.parametrize("name", ["PeerStatus", "WorldState", "HandCommand", "decode_frame"])
def test_largest_payload_decodes_in_bounded_time(name: str) -> None:
    """A payload at most ``MAX_PAYLOAD`` long, as many small parts as fit (nodes, samples, waypoints, pixels), is
    decoded or rejected within seconds."""
    if name == "PeerStatus":
        node = SAMPLES[NodeReport].model_dump_json()
        payload = ('{"agent":"pr2","clock":1,"full":true,"nodes":[' + ",".join([node] * 40_000) + "]}").encode()
    elif name == "WorldState":
        track = ",".join(['{"t":1.0,"position":[0.1,0.2,0.3]}'] * 60_000)
        payload = ('{"seq":1,"sim_time":1.0,"objects":{},"effectors":{},"hand_track":{"h":[' + track + "]}}").encode()
    elif name == "HandCommand":
        path = ",".join(["[0.1,0.2,0.3]"] * 200_000)
        payload = ('{"request_id":"r","human":"h","action":"move","path":[' + path + "]}").encode()
    else:
        huge = HEADER.model_copy(update={"width": 700, "height": 700}).model_dump_json().encode()
        payload = frame_of(huge, bytes(8 * 700 * 700))
    assert len(payload) <= MAX_PAYLOAD
    start = time.perf_counter()
    result = outcome(DECODERS[name], payload)
    assert time.perf_counter() - start < 5.0
    if result is not None:
        assert_sound(result)


# ---------------------------------------------------------------------------------------------- Bus._decode
class Lines(logging.Handler):
    """Collects formatted log lines."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


@fuzz(150)
@given(data=st.data())
def test_bus_decode_drops_and_counts_what_decoders_reject(data: st.DataObject) -> None:
    """``Bus._decode`` (no Zenoh session needed) returns exactly what the decoder accepts; everything else is None,
    counted in ``dropped`` and logged once with the key and the message kind."""
    name = data.draw(st.sampled_from(list(DECODERS)), label="decoder")
    payload = data.draw(payloads_for(name), label="payload")
    bus = Bus(BusConfig(), "fuzz")
    lines = Lines()
    log = logging.getLogger("hrteam.bus")
    log.addHandler(lines)
    try:
        got = bus._decode(DECODERS[name], name, "hrteam/fuzz/k", payload)
    finally:
        log.removeHandler(lines)
    expected = outcome(DECODERS[name], payload)
    assert (got is None) == (expected is None)
    assert bus.dropped == (1 if got is None else 0)
    if got is None:
        assert len(lines.lines) == 1 and "hrteam/fuzz/k" in lines.lines[0] and name in lines.lines[0]
    else:
        assert_sound(got)
        assert lines.lines == []


# ---------------------------------------------------------------------------------------------- handlers
class Wire:
    """Stands in for Zenoh under an unopened Bus: records what the teammate puts, by key."""

    MODELS: dict[str, type[Message]] = {
        "peer/claim": Claim, "peer/reply": ClaimReply, "peer/status": PeerStatus,
        "event": NodeEvent, "intent": IntentEvent, "world/command": PickPlace, "world/stop": ArmStop,
        "dialog/question": Question, "dialog/answer": DialogAnswer, "world/reply": PickPlaceResult,
        "world/hand_reply": HandResult,
    }

    def __init__(self, bus: Bus) -> None:
        self.sent: list[tuple[str, bytes]] = []
        bus.put = self.put  # type: ignore[method-assign]  # the test double replaces this one bus's put

    def put(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        self.sent.append((key, payload))

    def assert_all_decode(self) -> None:
        """Every message the teammate sent is one its peers accept."""
        for key, payload in self.sent:
            topic = key.split("/", 2)[2]
            model = next(m for prefix, m in self.MODELS.items() if topic.startswith(prefix))
            assert outcome(model.model_validate_json, payload) is not None, (key, payload[:200])


M = TypeVar("M", bound=Message)


def decoded(model: type[M], doc: object) -> M | None:
    """The message the bus would deliver for ``doc``, or None when it would drop it."""
    result = outcome(model.model_validate_json, dumps(doc))
    return result if isinstance(result, model) else None


TEAM_TREE = TaskTree.from_spec(TEAM.task)
BEHAVIORS = sorted(TEAM_TREE.behaviors)
NODE_NAMES = st.sampled_from([*BEHAVIORS, *sorted(set(TEAM_TREE.nodes) - set(BEHAVIORS)), "PLACE-spoon", "x" * 64])
AGENTS = st.sampled_from(["pr2", "baxter", "intruder", "grasp-pr2", "human"])


def mostly(usual: st.SearchStrategy, rare: st.SearchStrategy) -> st.SearchStrategy:
    """``usual`` three times in four: handler fuzzers need most messages to get past the schema."""
    return st.one_of(usual, usual, usual, rare)


CLOCKS = mostly(st.integers(0, 40), st.sampled_from([2**62, 2**62 + 1, 2**63 - 1, 2**63, Raw("9" * 4300)]))
FLOATS = mostly(st.floats(-10, 10), st.sampled_from([0.0, -0.0, 5e-324, 1e300, -1e308, float("nan")]))
REPORTS = st.fixed_dictionaries({
    "node": NODE_NAMES, "state": st.sampled_from(["inactive", "active", "working", "done"]),
    "activation_level": FLOATS, "activation_potential": FLOATS,
})
STATUS = st.fixed_dictionaries({
    "agent": AGENTS, "clock": CLOCKS, "full": st.booleans(), "nodes": st.lists(REPORTS, max_size=8),
    "done_by": st.dictionaries(NODE_NAMES, AGENTS, max_size=4),
})
PEER_MESSAGES = st.one_of(
    st.tuples(st.just(Claim), st.fixed_dictionaries({"agent": AGENTS, "node": NODE_NAMES, "clock": CLOCKS})),
    st.tuples(st.just(ClaimReply), st.fixed_dictionaries({
        "agent": AGENTS, "to": AGENTS, "node": NODE_NAMES, "clock": CLOCKS, "claim_clock": CLOCKS,
        "granted": st.booleans(), "reason": st.sampled_from(["free", "working", "done", "earlier-claim", "excluded"]),
    })),
    st.tuples(st.just(PeerStatus), STATUS),
    st.tuples(st.just("alive"), st.tuples(AGENTS, st.booleans())),
)


def snapshot(tree: TaskTree) -> tuple:
    return tree.complete, tuple((n, b.done, b.done_by, b.working_by) for n, b in sorted(tree.behaviors.items()))


@fuzz(150)
@given(doc=STATUS)
def test_apply_status_takes_any_valid_status_and_a_duplicate_changes_nothing(doc: dict) -> None:
    """Any valid status (unknown, goal and repeated node names, any doer) folds into the tree without raising, leaves
    the tree's behaviors as they were, and the same status again (a duplicate on the wire) changes nothing."""
    msg = decoded(PeerStatus, doc)
    assume(msg is not None)
    assert msg is not None
    tree = TaskTree.from_spec(TEAM.task)
    apply_status(tree, msg)
    once = snapshot(tree)
    apply_status(tree, msg)
    assert snapshot(tree) == once
    assert sorted(tree.behaviors) == BEHAVIORS
    for b in tree.behaviors.values():
        assert not b.done or b.done_by is not None
    choice = tree.update({n: 1.0 for n in BEHAVIORS})
    assert choice is None or choice in tree.eligible()
    for n in tree.nodes:
        tree.state_of(n, "pr2")


@fuzz(80)
@given(inbox=st.lists(PEER_MESSAGES, max_size=12), node=st.sampled_from(BEHAVIORS))
def test_peer_protocol_takes_any_valid_traffic_and_its_own_messages_stay_valid(inbox: list, node: str) -> None:
    """Whatever valid claims, replies and statuses arrive, this teammate's next claim, replies and
    statuses are still messages its peers accept (a forged clock must not push its own clock off the wire)."""
    bus = Bus(BusConfig(), "fuzz")
    wire = Wire(bus)
    peers = PeerProtocol("pr2", TaskTree.from_spec(TEAM.task), {"pr2", "baxter"}, bus)
    handlers: dict[type[Message], Handler] = {
        Claim: peers._on_claim, ClaimReply: peers._on_reply, PeerStatus: peers._on_status,
    }
    for kind, doc in inbox:
        if kind == "alive":
            peers._on_alive(*doc)
            continue
        msg = decoded(kind, doc)
        if msg is not None:
            handlers[kind](msg, "hrteam/fuzz/peer")
    peers.emit_changes()
    peers.publish_full_status()
    peers._on_alive("baxter", False)
    asyncio.run(asyncio.wait_for(peers.claim(node), 5.0))
    peers.finish(node, placed=False)
    assert wire.sent
    wire.assert_all_decode()


OBJECT_NAMES = st.sampled_from([*PEOPLE.objects, "spoon"])
COORDS = mostly(st.floats(-1.0, 1.5), st.sampled_from([0.0, 0.625, 5e-324, 1e5, -1e5, 1e300, -BIGGEST]))
VEC3 = st.lists(COORDS, min_size=3, max_size=3)
QUATS = st.lists(mostly(st.floats(-1, 1), st.sampled_from([0.0, 1e300, -1e300, 5e-324])), min_size=4, max_size=4)
POSES = st.fixed_dictionaries({"position": VEC3, "orientation": QUATS})
TIMES = mostly(st.floats(0, 100), st.sampled_from([0.0, 1e308, -1e308, 5e-324, -5.0]))
SAMPLED = st.lists(st.fixed_dictionaries({"t": TIMES, "position": VEC3}), max_size=6)
TRACKS = mostly(SAMPLED.map(lambda track: sorted(track, key=lambda s: s["t"])), SAMPLED)
WORLDS = st.fixed_dictionaries({
    "seq": st.integers(-3, 40), "sim_time": TIMES,
    "objects": st.dictionaries(OBJECT_NAMES, POSES, max_size=5),
    "effectors": st.dictionaries(
        st.sampled_from(["pr2", "baxter", "ghost"]), st.fixed_dictionaries({"pose": POSES, "busy": st.booleans()}),
        max_size=3,
    ),
    "hands": st.dictionaries(st.sampled_from(["human", "ghost"]), POSES, max_size=2),
    "hand_track": st.dictionaries(st.sampled_from(["human", "ghost"]), TRACKS, max_size=2),
})
OBJECT_GRASPS = OBJECT_NAMES.flatmap(lambda name: st.fixed_dictionaries({
    "object": st.just(name), "score": st.floats(0, 100), "grasp": st.none() | POSES, "position": st.none() | VEC3,
}))
SCORES = st.fixed_dictionaries({
    "robot": st.sampled_from(["pr2", "baxter"]), "seq": st.integers(0, 40), "frame_seq": st.integers(0, 40),
    "sim_time": TIMES, "objects": st.dictionaries(OBJECT_NAMES, OBJECT_GRASPS, max_size=4),
})
ROBOT_MESSAGES = st.one_of(
    st.tuples(st.just(WorldState), WORLDS),
    st.tuples(st.just(GraspScores), SCORES),
    st.tuples(st.just(PickPlaceResult), st.fixed_dictionaries({
        "request_id": st.sampled_from(["pr2-1", "baxter-1", "x"]), "robot": AGENTS, "object": OBJECT_NAMES,
        "outcome": st.sampled_from(["placed", "failed", "refused", "busy", "rejected", "stopped"]),
        "sim_duration": TIMES,
    })),
    st.tuples(st.just(DialogAnswer), st.fixed_dictionaries({
        "id": st.sampled_from(["pr2-q1", "x"]), "human": AGENTS, "robot": AGENTS, "node": NODE_NAMES,
        "decision": st.sampled_from(["continue", "concede"]), "wall_time": TIMES,
    })),
)


@fuzz(80)
@given(inbox=st.lists(ROBOT_MESSAGES, min_size=1, max_size=8), me=st.sampled_from(["pr2", "baxter"]))
def test_robot_handlers_take_any_valid_world_grasps_results_and_answers(inbox: list, me: str) -> None:
    """After any valid world states, grasp scores, results and answers the robot's handlers have not raised, its
    potentials are finite, and what it published meanwhile (intents, its model of the person) is valid."""
    bus = Bus(BusConfig(), "fuzz")
    wire = Wire(bus)
    robot = RobotTeammate(PEOPLE, me, bus)
    handlers: dict[type[Message], Handler] = {
        WorldState: robot._on_world, GraspScores: robot._on_grasps, PickPlaceResult: robot._on_result,
        DialogAnswer: robot._on_answer,
    }
    for kind, doc in inbox:
        msg = decoded(kind, doc)
        if msg is None:
            continue
        handlers[kind](msg, "hrteam/fuzz/k")
        potentials = robot.potentials()
        assert all(math.isfinite(v) and v >= 0 for v in potentials.values()), potentials
        try:
            robot.check_possible()
        except TaskImpossible:
            pass
    wire.assert_all_decode()


@pytest.fixture(scope="module")
def world_server() -> Iterator[tuple[WorldServer, Wire]]:
    """The human-robot world (both arms, the person's hand) served in-process, its bus a recording stand-in."""
    from tests.in_process import served_world

    with served_world(PEOPLE, "fuzz") as server:
        yield server, Wire(server.bus)


GRASP_POSES = st.fixed_dictionaries({
    "position": st.lists(
        mostly(st.floats(-0.5, 1.0), st.sampled_from([0.0, 5e-324, 1e5, -1e300, BIGGEST])), min_size=3, max_size=3,
    ),
    "orientation": QUATS,
})
WORLD_COMMANDS = st.one_of(
    st.tuples(st.just(PickPlace), st.fixed_dictionaries({
        "request_id": st.sampled_from(["f1", "f2", "f3"]), "robot": st.sampled_from(["pr2", "baxter", "ghost"]),
        "object": OBJECT_NAMES, "grasp": GRASP_POSES, "goal": GRASP_POSES.map(lambda pose: pose["position"]),
    })),
    st.tuples(st.just(HandCommand), st.fixed_dictionaries({
        "request_id": st.sampled_from(["h1", "h2"]), "human": st.sampled_from(["human", "ghost"]),
        "action": st.sampled_from(["move", "move", "grasp", "release"]),
        "path": st.lists(GRASP_POSES.map(lambda pose: pose["position"]), max_size=5),
        "duration": mostly(st.floats(0, 2), st.sampled_from([0.0, 5e-324, 600.0])), "object": st.none() | OBJECT_NAMES,
    })),
    st.tuples(st.just(ArmStop), st.fixed_dictionaries({
        "robot": st.sampled_from(["pr2", "baxter", "ghost"]), "request_id": st.none() | st.sampled_from(["f1", "f2"]),
    })),
)


@pytest.mark.timeout(60, method="thread")  # a hang inside pybullet cannot be interrupted by a signal
@fuzz(20)
@given(inbox=st.lists(WORLD_COMMANDS, min_size=1, max_size=4))
def test_world_serves_any_valid_commands_and_keeps_publishing_valid_states(
    world_server: tuple[WorldServer, Wire], inbox: list,
) -> None:
    """Pick-and-place, hand and stop commands the schema admits neither raise in the world's handlers nor stop its
    step loop, and every world state and reply afterwards is valid on the wire."""
    server, wire = world_server
    handlers: dict[type[Message], Handler] = {
        PickPlace: server.on_command, HandCommand: server.on_hand, ArmStop: server.on_stop,
    }
    keys = server.bus.keys
    for kind, doc in inbox:
        msg = decoded(kind, doc)
        if msg is None:
            continue
        name = doc.get("robot") or doc.get("human")
        key = {PickPlace: keys.world_command, HandCommand: keys.world_hand, ArmStop: keys.world_stop}[kind](name)
        handlers[kind](msg, key)
        server.step(40)
        assert_sound(server.state())
    wire.assert_all_decode()


def commanded_grasp(
    me: str, obj: str, seen: list[float], grasp_at: list[float], frame_at: list[float] | None, orientation: list[float],
    score: float,
) -> PickPlace:
    """The pick-and-place ``me`` would command for ``obj`` seen at ``seen`` with the module's grasp at ``grasp_at``
    (found when the object was at ``frame_at``); raises where the robot would."""
    robot = RobotTeammate(PEOPLE, me, Bus(BusConfig(), "fuzz"))
    world = decoded(WorldState, {"seq": 1, "sim_time": 1.0, "effectors": {},
                                 "objects": {obj: {"position": seen, "orientation": orientation}}})
    grasp = {"position": grasp_at, "orientation": orientation}
    scores = decoded(GraspScores, {"robot": me, "seq": 1, "frame_seq": 1, "sim_time": 1.0, "objects": {obj: {
        "object": obj, "score": score, "grasp": grasp, "position": frame_at}}})
    assert world is not None and scores is not None
    robot._on_world(world, "hrteam/fuzz/world/state")
    robot._on_grasps(scores, "hrteam/fuzz/grasp/pr2")
    return PickPlace(request_id=f"{me}-1", robot=me, object=obj, grasp=robot.grasp_for(obj), goal=(0.3, 0.1, 0.67))


def positions(extremes: list[float]) -> st.SearchStrategy[list[float]]:
    return st.lists(st.sampled_from([0.0, 0.7, 5e-324, *extremes]) | st.floats(-1, 1), min_size=3, max_size=3)


@fuzz(40)
@given(
    me=st.sampled_from(["pr2", "baxter"]), obj=st.sampled_from(sorted(PEOPLE.objects)), seen=positions([1e5, -1e5]),
    grasp_at=positions([1e5, -1e5]), frame_at=st.none() | positions([1e5, -1e5]), orientation=QUATS,
    score=st.floats(0, 100),
)
def test_robot_commands_a_valid_grasp_for_any_object_and_grasp_pose_in_range(
    me: str, obj: str, seen: list[float], grasp_at: list[float], frame_at: list[float] | None,
    orientation: list[float], score: float,
) -> None:
    """Any orientation (zero, denormal, huge) and positions up to 100 km: the robot's grasp is a valid command."""
    commanded_grasp(me, obj, seen, grasp_at, frame_at, orientation, score)


FAR_POSITIONS = st.lists(st.sampled_from([0.0, 0.7, BIGGEST, -BIGGEST]), min_size=3, max_size=3)


@fuzz(40, shrink=False)
@given(
    me=st.sampled_from(["pr2", "baxter"]), obj=st.sampled_from(sorted(PEOPLE.objects)), seen=FAR_POSITIONS,
    grasp_at=FAR_POSITIONS, frame_at=FAR_POSITIONS, orientation=QUATS, score=st.floats(1, 100),
)
def test_robot_commands_a_valid_grasp_for_any_valid_object_and_grasp_pose(
    me: str, obj: str, seen: list[float], grasp_at: list[float], frame_at: list[float],
    orientation: list[float], score: float,
) -> None:
    """Positions anywhere the schema admits (finite): the robot's grasp must still be a valid command."""
    commanded_grasp(me, obj, seen, grasp_at, frame_at, orientation, score)


RECORDS = st.one_of(
    st.tuples(st.just(NodeEvent), st.fixed_dictionaries({
        "agent": AGENTS | st.sampled_from(["pr2/model:human", "baxter/model:ghost"]), "node": NODE_NAMES,
        "state": st.sampled_from(["inactive", "active", "working", "done"]), "wall_time": TIMES, "sim_time": TIMES,
        "by": st.none() | AGENTS, "detail": st.sampled_from(["", "claim-lost to baxter", "placed", "\u0000"]),
    })),
    st.tuples(st.just(HumanTruth), st.fixed_dictionaries({
        "human": AGENTS, "node": st.none() | NODE_NAMES, "object": st.none() | OBJECT_NAMES,
        "state": st.sampled_from(["idle", "deciding", "reaching", "carrying", "placed", "conceded", "done"]),
        "wall_time": TIMES, "sim_time": TIMES,
    })),
    st.tuples(st.just(IntentEvent), st.fixed_dictionaries({
        "robot": AGENTS, "human": AGENTS, "object": OBJECT_NAMES, "node": st.none() | NODE_NAMES,
        "confidence": FLOATS, "wall_time": TIMES, "sim_time": TIMES,
    })),
    st.tuples(st.just(Question), st.fixed_dictionaries({
        "id": st.sampled_from(["q1", "q2"]), "robot": AGENTS, "human": AGENTS, "node": NODE_NAMES,
        "object": OBJECT_NAMES, "wall_time": TIMES,
    })),
    st.tuples(st.just(DialogAnswer), st.fixed_dictionaries({
        "id": st.sampled_from(["q1", "q2"]), "human": AGENTS, "robot": AGENTS, "node": NODE_NAMES,
        "decision": st.sampled_from(["continue", "concede"]), "wall_time": TIMES, "timed_out": st.booleans(),
    })),
    st.tuples(st.just(GraspScores), SCORES),
)


@fuzz(60)
@given(inbox=st.lists(RECORDS, max_size=12), scenario=st.sampled_from([TEAM, PEOPLE]))
def test_recorder_takes_any_valid_records_and_still_writes_a_summary(inbox: list, scenario: Scenario) -> None:
    with tempfile.TemporaryDirectory() as out:
        rec = Recorder(Path(out), scenario, started=0.0)
        handlers: dict[type[Message], Callable[[Any], None]] = {
            NodeEvent: rec.on_event, HumanTruth: rec.on_truth, IntentEvent: rec.on_intent, Question: rec.on_question,
            DialogAnswer: rec.on_answer, GraspScores: rec.on_grasps,
        }
        try:
            for kind, doc in inbox:
                msg = decoded(kind, doc)
                if msg is not None:
                    handlers[kind](msg)
            summary = rec.summary(scenario, ended="complete", wall_s=1.0)
            rec.write_scores()
        finally:
            rec.close()
        assert json.loads((Path(out) / "summary.json").read_text()) == json.loads(json.dumps(summary))
        assert len((Path(out) / "events.jsonl").read_text().splitlines()) == len(rec.events)


@pytest.fixture(scope="module")
def head_frames() -> dict[str, tuple[dict, np.ndarray, np.ndarray]]:
    """One real 128x96 head-camera frame per robot of the team scenario (header as JSON, depth, segmentation)."""
    import pybullet as p

    from world.camera import render_head_camera
    from world.scene import build_scene

    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(TEAM, client)
        frames = {}
        for t in TEAM.teammates:
            spec = t.camera.model_copy(update={"width": 128, "height": 96})
            header, depth, seg = render_head_camera(scene, t.name, 0, 0.0, spec)
            frames[t.name] = (json.loads(header.model_dump_json()), depth, seg)
        return frames
    finally:
        p.disconnect(client)


def matrix(kind: str, m: list[float], rng: np.random.Generator) -> list[float]:
    return {
        "keep": m, "zero": [0.0] * 16, "ones": [1.0] * 16,
        "huge": [v * 1e300 for v in m], "tiny": [v * 1e-300 for v in m],
        "flat": [*m[:12], 0.0, 0.0, 0.0, 0.0], "random": rng.uniform(-2, 2, 16).tolist(), "identity": IDENTITY,
    }[kind]


def corrupt_depth(kind: str, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    d = depth.astype(np.float64)
    patch = rng.random(d.shape) < 0.3
    out = {
        "keep": d, "nan": np.where(patch, np.nan, d), "inf": np.where(patch, np.inf, d), "negative": -d,
        "zero": np.zeros_like(d), "huge": np.full_like(d, 3e38), "noise": d + rng.normal(0, 0.05, d.shape),
        "random": rng.uniform(-1e6, 1e6, d.shape),
    }[kind]
    return out.astype(np.float32)


def corrupt_seg(kind: str, seg: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return {
        "keep": seg, "unknown": np.where(seg >= 0, seg + 1000, seg), "one": np.where(seg >= 0, seg.max(), seg),
        "shuffle": rng.permutation(seg.ravel()).reshape(seg.shape), "none": np.full_like(seg, -1),
        "random": rng.integers(-1, 12, seg.shape, dtype=np.int32),
    }[kind].astype(np.int32)


def corrupt_labels(kind: str, labels: dict[str, str]) -> dict[str, str]:
    ids = sorted(labels)
    return {
        "keep": labels, "empty": {}, "spoon": {**labels, ids[0]: "spoon"},
        "twice": {**labels, ids[1]: labels[ids[0]]},
        "shifted": {i: labels[j] for i, j in zip(ids, ids[1:] + ids[:1], strict=True)},
    }[kind]


@fuzz(25)
@given(
    robot=st.sampled_from(["pr2", "baxter"]),
    view=st.sampled_from(["keep"] * 4 + ["zero", "huge", "tiny", "flat", "random"]),
    proj=st.sampled_from(["keep"] * 4 + ["zero", "ones", "identity", "random"]),
    clip=st.sampled_from([None, None, (1e-9, 1e9), (0.5, 0.500001), (2.0, 1.0)]),
    depth_kind=st.sampled_from(["keep", "keep", "nan", "inf", "negative", "zero", "huge", "noise", "random"]),
    seg_kind=st.sampled_from(["keep", "keep", "unknown", "one", "shuffle", "none", "random"]),
    labels_kind=st.sampled_from(["keep", "keep", "empty", "spoon", "twice", "shifted"]),
    seed=st.integers(0, 2**16), world=st.none() | st.just(SAMPLES[WorldState]),
)
def test_grasp_module_scores_any_frame_the_decoder_accepts(
    head_frames: dict[str, tuple[dict, np.ndarray, np.ndarray]], robot: str, view: str, proj: str,
    clip: tuple[float, float] | None, depth_kind: str, seg_kind: str, labels_kind: str, seed: int,
    world: WorldState | None,
) -> None:
    """A real head-camera frame with corrupted matrices, clip planes, depth, segmentation or labels: if
    ``decode_frame`` lets it through, the grasp module scores it. Scoring runs in the module's one serving loop, so
    an exception there would end that robot's grasp scores for the rest of the run."""
    from grasping.module import Frame, GraspScorer

    doc, depth, seg = head_frames[robot]
    rng = np.random.default_rng(seed)
    header = {**doc, "view_matrix": matrix(view, doc["view_matrix"], rng),
              "proj_matrix": matrix(proj, doc["proj_matrix"], rng),
              "labels": corrupt_labels(labels_kind, doc["labels"])}
    if clip is not None:
        header["near"], header["far"] = clip
    body = (corrupt_depth(depth_kind, depth, rng).astype("<f4").tobytes()
            + corrupt_seg(seg_kind, seg, rng).astype("<i4").tobytes())
    frame = outcome(decode_frame, frame_of(dumps(header), body))
    if frame is None:
        return
    scores = GraspScorer(TEAM, robot, reach=None, seed=seed).score_frame(Frame(*frame), world)
    assert isinstance(scores, GraspScores) and set(scores.objects) == set(TEAM.objects)
    assert_sound(scores)
