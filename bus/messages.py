"""The one place that defines every message schema on the bus (pydantic, JSON on the wire)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Quat = tuple[Finite, Finite, Finite, Finite]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
NodeState = Literal["inactive", "active", "working", "done"]


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(Message):
    position: Vec3
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)


class EffectorState(Message):
    """An arm's end effector (the grasp frame between the fingertips) and whether it is executing a command."""

    pose: Pose
    busy: bool = False


class WorldState(Message):
    """Physical truth, published by the world server at a steady rate."""

    seq: int
    sim_time: Finite
    objects: dict[Name, Pose]
    effectors: dict[Name, EffectorState]


class PickPlace(Message):
    """Ask the world to move ``robot``'s arm: grasp ``object`` at ``grasp`` (gripper pose), put it at ``goal``."""

    request_id: Name
    robot: Name
    object: Name
    grasp: Pose
    goal: Vec3


class PickPlaceResult(Message):
    """What the simulation saw after a pick-and-place command."""

    request_id: Name
    robot: Name
    object: Name
    outcome: Literal["placed", "failed", "busy", "rejected"]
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
    clock: int = Field(ge=0)
    full: bool
    nodes: list[NodeReport]
    done_by: dict[Name, Name] = Field(default_factory=dict)


class Claim(Message):
    """A timestamped request to work on ``node``; peers answer each (node, clock, agent) idempotently."""

    agent: Name
    node: Name
    clock: int = Field(ge=0)


class ClaimReply(Message):
    """A peer's answer to one claim."""

    agent: Name
    to: Name
    node: Name
    clock: int = Field(ge=0)
    claim_clock: int = Field(ge=0)
    granted: bool
    reason: Literal["free", "working", "done", "earlier-claim", "excluded"]


class Release(Message):
    """The claimant gives ``node`` up (lost its claim, or its work failed); peers may claim it again."""

    agent: Name
    node: Name
    clock: int = Field(ge=0)
    claim_clock: int = Field(ge=0)


class NodeEvent(Message):
    """One state change of a behavior node on one teammate, for the recorder."""

    agent: Name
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
    position: Vec3 | None = None


class GraspScores(Message):
    """A robot's per-object filtered grasp scores (0-100) and best grasp poses (world frame), from one camera frame."""

    robot: Name
    seq: int = Field(ge=0)
    frame_seq: int = Field(ge=0)
    sim_time: Finite
    latency_ms: Finite = 0.0
    objects: dict[Name, ObjectGrasp]
