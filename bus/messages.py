"""The one place that defines every message schema on the bus (pydantic, JSON on the wire).

Camera frames are the one binary message: a JSON ``CameraHeader`` followed by raw depth and segmentation
arrays (``encode_frame`` / ``decode_frame``).
"""

from __future__ import annotations

import struct
from itertools import pairwise
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from bus.vocabulary import Decision, HandAction, NodeState, Outcome, Reason, TruthState

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
# Lamport clocks fit a signed 64-bit integer; teammates ignore clocks past half of it (``agents.peer.CLOCK_HORIZON``)
# so that a forged clock cannot push the receiver's own next clock off the wire.
MAX_CLOCK = 2**63 - 1
Clock = Annotated[int, Field(ge=0, le=MAX_CLOCK)]
Quat = tuple[Finite, Finite, Finite, Finite]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
MAX_TEAM = 256  # teammates a message may list


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(Message):
    position: Vec3
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)


class EffectorState(Message):
    """An arm's end effector (the grasp frame between the fingertips), whether it is executing a command, the
    object that command is taking to its goal (none while the arm stops: it puts the object back), whether the
    command's outcome is settled and the arm backs away (``retreating``: its robot decides again soon), and its
    joint positions (arm joints then fingers, rad and m), from which a simulated camera draws the arm; a mobile
    manipulator's also where its base stands (``base``, the chassis on the floor)."""

    pose: Pose
    busy: bool = False
    working_on: Name | None = None
    retreating: bool = False
    joints: Annotated[list[Finite], Field(max_length=32)] = Field(default_factory=list)
    base: Pose | None = None


class HandSample(Message):
    """Where a person's hand was at simulated time ``t``: one sample of the world's hand tracker."""

    t: Finite
    position: Vec3


class WorldState(Message):
    """Physical truth, published by the world server at a steady rate (``hands``: each person's hand now).

    ``hand_track`` repeats each hand's last samples at a fixed simulated rate, so a watcher that loses a state, or
    gets states unevenly while the world renders, still sees the hand's path sample by sample."""

    seq: int
    sim_time: Finite
    objects: dict[Name, Pose]
    effectors: dict[Name, EffectorState]
    hands: dict[Name, Pose] = Field(default_factory=dict)
    hand_track: dict[Name, Annotated[list[HandSample], Field(max_length=64)]] = Field(default_factory=dict)
    # the robots whose grasp modules' scores hold simulated time back now (``world.pacing``)
    paced_by: Annotated[list[Name], Field(max_length=64)] = Field(default_factory=list)

    @field_validator("hand_track")
    @classmethod
    def _in_time_order(cls, track: dict[str, list[HandSample]]) -> dict[str, list[HandSample]]:
        """Watchers fold a track sample by sample; one that runs backwards in time is not a track the world sends."""
        for human, samples in track.items():
            if any(later.t < earlier.t for earlier, later in pairwise(samples)):
                raise ValueError(f"hand_track[{human}] runs backwards in time")
        return track


class PickPlace(Message):
    """Ask the world to move ``robot``'s arm: grasp ``object`` at ``grasp`` (gripper pose), put it at ``goal``."""

    request_id: Name
    robot: Name
    object: Name
    grasp: Pose
    goal: Vec3


class PickPlaceResult(Message):
    """What the simulation saw after a pick-and-place command. ``refused``: the arm's planner found no way
    through it clear of the table and the other objects, and the arm never moved; ``failed``: the arm tried and
    the physics left the object somewhere other than upright at its goal (the detail says how)."""

    request_id: Name
    robot: Name
    object: Name
    outcome: Outcome
    detail: str = ""
    object_pose: Pose | None = None
    sim_duration: Finite = 0.0


class NodeReport(Message):
    """One behavior node's state in a teammate's tree."""

    node: Name
    state: NodeState
    activation_level: Finite = 0.0
    activation_potential: Finite = 0.0


class PeerStatus(Message):
    """A teammate's view of its behavior nodes: the changed ones, or all of them when ``full``."""

    agent: Name
    clock: Clock
    full: bool
    nodes: list[NodeReport]
    done_by: dict[Name, Name] = Field(default_factory=dict)


class Claim(Message):
    """A timestamped request to work on ``node``; peers answer each (node, clock, agent) idempotently. A resend
    lists in ``ask`` the peers whose answers are still missing (empty: every peer answers)."""

    agent: Name
    node: Name
    clock: Clock
    ask: Annotated[list[Name], Field(max_length=MAX_TEAM)] = Field(default_factory=list)


class ClaimReply(Message):
    """A peer's answer to one claim."""

    agent: Name
    to: Name
    node: Name
    clock: Clock
    claim_clock: Clock
    granted: bool
    reason: Reason


class ArmStop(Message):
    """Stop ``robot``'s current command where it is (a human turned out to want the same object)."""

    robot: Name
    request_id: Name | None = None


class HandCommand(Message):
    """Move a person's hand along ``path`` (equally spaced in time over ``duration`` simulated seconds), hold it
    where it is now (stopping a move), grasp ``object`` (it must be within reach of the hand) or release what the
    hand holds."""

    request_id: Name
    human: Name
    action: HandAction
    path: Annotated[list[Vec3], Field(max_length=4000)] = Field(default_factory=list)
    duration: Annotated[float, Field(ge=0, le=600, allow_inf_nan=False)] = 0.0
    object: Name | None = None


class HandResult(Message):
    """What the world did with a HandCommand."""

    request_id: Name
    human: Name
    action: HandAction
    ok: bool
    detail: str = ""
    hand: Pose | None = None


class HumanTruth(Message):
    """A simulated person's true intent and state, for evaluation only: no robot may subscribe to it."""

    human: Name
    node: Name | None = None
    object: Name | None = None
    state: TruthState
    wall_time: Finite
    sim_time: Finite = 0.0


class IntentEvent(Message):
    """A robot recognised, from the hand alone, which object a person is going for."""

    robot: Name
    human: Name
    object: Name
    node: Name | None = None
    confidence: Finite = 0.0
    wall_time: Finite
    sim_time: Finite = 0.0


class Question(Message):
    """A robot asks a person (yes/no) whether they continue with ``node``: both want it."""

    id: Name
    robot: Name
    human: Name
    node: Name
    object: Name
    wall_time: Finite


class DialogAnswer(Message):
    """The person's answer: ``continue`` (the robot moves on) or ``concede`` (the robot takes it)."""

    id: Name
    human: Name
    robot: Name
    node: Name
    decision: Decision
    wall_time: Finite
    timed_out: bool = False


class OpenQuestion(Message):
    """A robot's question waiting for the answer of a person played from the dashboard: the robot waits
    ``timeout_s`` simulated seconds from ``asked_sim`` (the person's clock when it arrived), then takes silence as
    "I continue"."""

    id: Name
    robot: Name
    node: Name
    object: Name
    asked_sim: Finite
    timeout_s: Annotated[float, Field(gt=0, le=600, allow_inf_nan=False)]


Note = Annotated[str, Field(max_length=200)]


class PersonPrompt(Message):
    """What a person played from the dashboard may do now (published by the person's process, again whenever it
    changes and once a second): the behaviors the task allows them (``contested``: those among them a robot works
    on, by that robot, which the person may still turn to), the question waiting for their answer, and the
    person's last line of news."""

    human: Name
    seq: int = Field(ge=0)
    wall_time: Finite
    sim_time: Finite = 0.0
    choosing: bool = False
    choices: Annotated[list[Name], Field(max_length=256)] = Field(default_factory=list)
    contested: Annotated[dict[Name, Name], Field(max_length=256)] = Field(default_factory=dict)
    question: OpenQuestion | None = None
    doing: Name | None = None
    note: Note = ""


class PersonInput(Message):
    """A click on the dashboard for a person played from it: the behavior to do next (``node``), or the answer
    (``decision``) to the question ``question``; the person's process turns an answer into its ``DialogAnswer``."""

    human: Name
    node: Name | None = None
    question: Name | None = None
    decision: Decision | None = None
    wall_time: Finite

    @model_validator(mode="after")
    def _one_thing(self) -> PersonInput:
        if (self.node is None) == (self.question is None) or (self.question is None) != (self.decision is None):
            raise ValueError("a choice (node) or an answer (question and decision), exactly one")
        return self


ModelAgent = Annotated[str, Field(min_length=1, max_length=96, pattern=r"^[A-Za-z0-9_.:-]+(/model:[A-Za-z0-9_.-]+)?$")]


class NodeEvent(Message):
    """One state change of a behavior node on one teammate (or a robot's model of a person: ``robot/model:person``)."""

    agent: ModelAgent
    node: Name
    state: NodeState
    wall_time: Finite
    sim_time: Finite = 0.0
    by: Name | None = None
    detail: str = ""


class ObjectGrasp(Message):
    """One object as one robot's grasp module sees it: the best grasp after both filters, and why."""

    object: Name
    score: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]
    raw_score: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 0.0
    grasp: Pose | None = None
    candidates: int = Field(default=0, ge=0)
    reachable: bool = False
    orientation_ok: bool = False
    liftable: bool = Field(default=True, description="False: heavier than the arm's payload, so not scored")
    position: Vec3 | None = None


class GraspScores(Message):
    """A robot's per-object filtered grasp scores (0-100) and best grasp poses (world frame), from one camera frame."""

    robot: Name
    seq: int = Field(ge=0)
    frame_seq: int = Field(ge=0)
    sim_time: Finite
    latency_ms: Finite = 0.0
    objects: dict[Name, ObjectGrasp]


BodyId = Annotated[str, Field(pattern=r"^[0-9]{1,9}$")]
Matrix4 = Annotated[list[Finite], Field(min_length=16, max_length=16)]
MAX_IMAGE_SIDE = 4096
MAX_HEADER = 1 << 20
# Depth is unprojected through the inverse of projection x view. Its condition number is about 60 for the shipped
# cameras and under 1e10 for any field of view and aspect the scenario schema admits with clip planes from 1 um to
# 1 km; a singular pair, whose inverse fails or means nothing in float64, is at 1/eps (about 1e16) or infinite.
MAX_CAMERA_CONDITION = 1e14
_LENGTH = struct.Struct("<I")


class CameraHeader(Message):
    """One head-camera frame's metadata: pybullet view/projection matrices (16 floats, column-major as
    pybullet returns them), clip planes (m), the camera's optical frame in the world (x right, y down, z along
    the optical axis), the robot base pose, and which segmentation body id is which object."""

    robot: Name
    seq: int = Field(ge=0)
    sim_time: Finite
    wall_time: Finite = 0.0
    width: int = Field(ge=1, le=MAX_IMAGE_SIDE)
    height: int = Field(ge=1, le=MAX_IMAGE_SIDE)
    view_matrix: Matrix4
    proj_matrix: Matrix4
    near: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    far: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    camera: Pose
    base: Pose
    labels: dict[BodyId, Name] = Field(default_factory=dict)


def encode_frame(header: CameraHeader, depth: np.ndarray, seg: np.ndarray) -> bytes:
    """Wire form of a camera frame: u32 LE header length, header JSON, metric depth float32 HxW (m along the
    optical axis), segmentation int32 HxW (body id, -1 for none)."""
    shape = (header.height, header.width)
    if depth.shape != shape or seg.shape != shape:
        raise ValueError(f"depth {depth.shape} and segmentation {seg.shape} must both be {shape}")
    head = header.model_dump_json().encode()
    return b"".join((
        _LENGTH.pack(len(head)), head,
        np.ascontiguousarray(depth, dtype="<f4").tobytes(), np.ascontiguousarray(seg, dtype="<i4").tobytes(),
    ))


def decode_frame(payload: bytes) -> tuple[CameraHeader, np.ndarray, np.ndarray]:
    """Inverse of ``encode_frame``; any truncated, oversized or inconsistent payload raises ``ValueError``."""
    buf = memoryview(payload)
    if len(buf) < _LENGTH.size:
        raise ValueError(f"camera frame truncated: {len(buf)} bytes, no header length")
    (n,) = _LENGTH.unpack_from(buf)
    if n > MAX_HEADER or _LENGTH.size + n > len(buf):
        raise ValueError(f"camera frame header length {n} does not fit a {len(buf)}-byte payload")
    try:
        header = CameraHeader.model_validate_json(bytes(buf[_LENGTH.size:_LENGTH.size + n]))
    except ValidationError as exc:
        first = exc.errors()[0]
        raise ValueError(f"camera frame header invalid: {first['msg']} at {first['loc']}") from None
    except ValueError as exc:
        raise ValueError(f"camera frame header invalid: {exc}") from None
    if header.far <= header.near:
        raise ValueError(f"camera frame far plane {header.far} is not beyond near plane {header.near}")
    camera = np.reshape(header.proj_matrix, (4, 4), order="F") @ np.reshape(header.view_matrix, (4, 4), order="F")
    with np.errstate(all="ignore"):
        if not np.isfinite(camera).all() or not np.linalg.cond(camera) <= MAX_CAMERA_CONDITION:
            raise ValueError("camera frame view and projection matrices cannot be inverted to unproject depth")
    pixels = header.width * header.height
    body = len(buf) - _LENGTH.size - n
    if body != 8 * pixels:
        raise ValueError(
            f"camera frame body is {body} bytes; {header.width}x{header.height} depth+segmentation needs {8 * pixels}"
        )
    start = _LENGTH.size + n
    depth = np.frombuffer(buf, dtype="<f4", count=pixels, offset=start).reshape(header.height, header.width)
    seg = np.frombuffer(buf, dtype="<i4", count=pixels, offset=start + 4 * pixels).reshape(header.height, header.width)
    return header, depth.astype(np.float32), seg.astype(np.int32)
