"""The scenario file format: task tree, objects, teammates and metric weights, validated with pydantic.

A scenario is the one input every process of a team reads; ``load_scenario`` turns any defect into a
``ScenarioError`` whose message is a single line naming the file, the field path and the problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from bus.vocabulary import Decision
from world.meshes import MeshError, MeshGeometry, measure
from world.meshes import resolve as resolve_mesh

# The arm models a teammate may be (``world.arms`` reads each from its robot description).
ArmModelName = Literal["panda", "iiwa", "xarm6", "husky-panda"]
ARM_MODELS: tuple[str, ...] = get_args(ArmModelName)
MOBILE_MODELS: tuple[str, ...] = ("husky-panda",)  # the models that drive (``world.mobile``)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Vec2 = tuple[Finite, Finite]
Vec3 = tuple[Finite, Finite, Finite]

GOAL_TYPES = ("THEN", "AND", "OR")
BEHAVIOR_TYPES = ("PLACE",)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TaskNode(Strict):
    """One node of the task tree: a goal node (THEN, AND, OR) with children, or a PLACE behavior on an object."""

    type: Literal["THEN", "AND", "OR", "PLACE"]
    name: str | None = None
    object: str | None = None
    children: list[TaskNode] = Field(default_factory=list)

    @model_validator(mode="after")
    def _shape(self) -> TaskNode:
        if self.type in GOAL_TYPES:
            if not self.children:
                raise ValueError(f"a {self.type} node needs at least one child")
            if self.object is not None:
                raise ValueError(f"a {self.type} node takes no object")
        else:
            if self.children:
                raise ValueError("a PLACE behavior has no children")
            if not self.object:
                raise ValueError("a PLACE behavior needs an object")
        return self

    @property
    def label(self) -> str:
        """The node's unique name: given, or PLACE-<object> for a behavior."""
        if self.name:
            return self.name
        if self.type == "PLACE":
            return f"PLACE-{self.object}"
        return self.type

    def walk(self, path: str = "task"):
        """Yield (field path, node) for this node and every descendant, depth first."""
        yield path, self
        for i, child in enumerate(self.children):
            yield from child.walk(f"{path}.children[{i}]")


class ObjectSpec(Strict):
    """A rigid object on the table: a primitive shape of the given bounding extents, or a mesh (``mesh``: a URDF or
    OBJ file, at ``scale``, turned by ``mesh_rpy`` so that its up is the object's; its ``size`` measured from the
    collision mesh, ``world.meshes``); mass, start and goal. ``symmetric``: the object looks the same turned half a
    turn about its vertical axis, so a single view may be completed by that turn (``grasping.candidates``); true of
    the primitives, and of a mesh only where the scenario says so. ``round``: a mesh that is upright any way up
    (a ball), as a sphere is: it rolls to a stop like one and is never tipped over."""

    @property
    def rolls(self) -> bool:
        """Round: a sphere, or a mesh the scenario calls round."""
        return self.shape == "sphere" or self.round

    shape: Literal["box", "cylinder", "sphere", "mesh"]
    mesh: str | None = Field(default=None, description="a URDF or OBJ file, beside the scenario or in pybullet_data")
    scale: Positive = 1.0
    mesh_rpy: Vec3 = Field(default=(0.0, 0.0, 0.0), description="roll, pitch, yaw (degrees) of the mesh file")
    size: Vec3 = Field(description="bounding extents x, y, z in metres (diameter for round shapes)")
    symmetric: bool = True
    round: bool = Field(default=False, description="any way up is upright (a ball): it may roll, never tip")
    mass: Positive
    start: Vec2 = Field(description="x, y of the object's centre on the table, world frame")
    start_yaw: Finite = 0.0
    goal: Vec2
    color: tuple[Finite, Finite, Finite, Finite] = (0.7, 0.7, 0.7, 1.0)

    @model_validator(mode="before")
    @classmethod
    def _measured(cls, data: Any, info: ValidationInfo) -> Any:
        """A mesh's size and symmetry default: measured from its file, and not symmetric unless said."""
        if not isinstance(data, dict) or data.get("shape") != "mesh":
            return data
        name = data.get("mesh")
        if not isinstance(name, str) or not name:
            raise _FieldProblem("mesh", "a mesh object needs mesh: a URDF or OBJ file")
        data = {"symmetric": False, **data}
        try:
            path = resolve_mesh(name, _root(info))
            data["mesh"] = str(path)
            if "size" not in data:
                data["size"] = _mesh_geometry(path, data.get("scale", 1.0), data.get("mesh_rpy")).extents
        except MeshError as exc:
            raise _FieldProblem("mesh", str(exc)) from None
        except OSError as exc:
            raise _FieldProblem("mesh", f"{name!r}: {exc.strerror or exc}") from None
        except (TypeError, ValueError, ArithmeticError):
            pass  # a malformed scale or mesh_rpy, which their own fields report
        return data

    @field_validator("size")
    @classmethod
    def _size(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(s <= 0 or s > 1.0 for s in v):
            raise ValueError("every extent must be in (0, 1] metres")
        return v

    @model_validator(mode="after")
    def _round(self) -> ObjectSpec:
        sx, sy, sz = self.size
        if self.shape == "cylinder" and abs(sx - sy) > 1e-9:
            raise ValueError("a cylinder's x and y extents (its diameter) must be equal")
        if self.shape == "sphere" and not (abs(sx - sy) < 1e-9 and abs(sx - sz) < 1e-9):
            raise ValueError("a sphere's three extents must be equal")
        if self.shape != "mesh":
            if self.mesh is not None or self.scale != 1.0 or self.mesh_rpy != (0.0, 0.0, 0.0):
                raise _FieldProblem("mesh", f"a {self.shape} takes no mesh, scale or mesh_rpy; only shape: mesh does")
            if self.round:
                raise _FieldProblem("round", f"a {self.shape} is not round; only a mesh is said to be (a sphere is)")
            return self
        measured = self.geometry.extents if self.geometry is not None else self.size
        if max(abs(a - b) for a, b in zip(self.size, measured, strict=True)) > SIZE_TOLERANCE:
            raise _FieldProblem("size", f"{list(self.size)} is not the mesh's measured extents "
                                f"{[round(e, 4) for e in measured]}; leave size out for a mesh")
        return self

    @property
    def geometry(self) -> MeshGeometry | None:
        """The mesh's measured geometry (read once per process), None for a primitive."""
        if self.mesh is None:
            return None
        return measure(Path(self.mesh), self.scale, self.mesh_rpy)

    @property
    def vertices(self) -> np.ndarray | None:
        """A mesh's collision vertices in its body frame (what ``world.geometry.width_along`` spans)."""
        geometry = self.geometry
        return geometry.collision.vertices if geometry is not None else None


# A mesh object's size given in the file may differ this much (m) from the extents measured from its mesh.
SIZE_TOLERANCE = 0.002


def _root(info: ValidationInfo) -> Path | None:
    """The folder of the scenario file being validated (what a mesh's relative path is relative to)."""
    context = info.context if isinstance(info.context, dict) else {}
    root = context.get("root")
    return Path(root) if root is not None else None


def _mesh_geometry(path: Path, scale: Any, rpy: Any) -> MeshGeometry:
    turn = (0.0, 0.0, 0.0) if rpy is None else tuple(float(v) for v in rpy)
    if len(turn) != 3 or isinstance(scale, bool):
        raise TypeError("mesh_rpy is three angles")
    return measure(path, float(scale), (turn[0], turn[1], turn[2]))


class GripperSpec(Strict):
    """Which approach directions the gripper may use: sideways (nearly parallel to the floor) or top-down."""

    orientation: Literal["sideways", "top-down", "any"]
    max_tilt_deg: Annotated[float, Field(ge=0, le=90)] = 20.0
    max_opening: Positive = 0.08


class DepthNoiseSpec(Strict):
    """The depth sensor's imperfections (``perception.cloud.SensorNoise``): Gaussian depth noise with sigma =
    ``sigma0 + sigma2 * depth**2`` (m), and each pixel lost with probability ``dropout``; off by default."""

    sigma0: Annotated[float, Field(ge=0, le=0.05, allow_inf_nan=False)] = 0.0
    sigma2: Annotated[float, Field(ge=0, le=0.05, allow_inf_nan=False)] = 0.0
    dropout: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)] = 0.0


class CameraSpec(Strict):
    """A robot's head camera: image size, vertical field of view, frames per simulated second (0 = off), its mount and
    the point it looks at, both in the base frame (x forward, y left, z up from the base at table height), and
    its depth noise (seeded by the world's ``--seed``)."""

    width: Annotated[int, Field(ge=16, le=2048)] = 320
    height: Annotated[int, Field(ge=16, le=2048)] = 240
    fov_deg: Annotated[float, Field(gt=10, lt=150)] = 60.0
    hz: Annotated[float, Field(ge=0, le=30)] = 1.0
    mount: Vec3 = (-0.15, 0.3, 0.55)
    look_at: Vec3 = (0.6, 0.0, 0.0)
    near: Positive = 0.05
    far: Positive = 3.0
    noise: DepthNoiseSpec = DepthNoiseSpec()

    @model_validator(mode="after")
    def _clip(self) -> CameraSpec:
        if self.far <= self.near:
            raise ValueError(f"far ({self.far}) must be beyond near ({self.near})")
        gaze = [b - a for a, b in zip(self.mount, self.look_at, strict=True)]
        if sum(g * g for g in gaze) < 1e-6 or gaze[0] ** 2 + gaze[1] ** 2 < 1e-6:
            raise ValueError("look_at must be away from mount and not straight above or below it")
        return self


class TeammateSpec(Strict):
    """A robot teammate: arm model, fixed base pose on the floor (x, y, yaw in degrees), gripper, head camera."""

    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_-]{0,31}$")]
    kind: Literal["robot"] = "robot"
    model: ArmModelName = "panda"
    base: Vec3
    gripper: GripperSpec
    camera: CameraSpec = CameraSpec()


class HumanStep(Strict):
    """One scripted step of a person: reach for ``object`` next (after ``wait_s`` simulated seconds; with
    ``after_robot``, counted from when a robot's arm is seen setting out for it), and how to answer if a robot
    asks about it."""

    object: str
    wait_s: Annotated[float, Field(ge=0, le=600, allow_inf_nan=False)] = 0.0
    after_robot: bool = False
    answer: Decision | None = None


class HumanPolicy(Strict):
    """How a simulated person chooses, moves and answers; every random draw comes from the run's --seed."""

    preferences: list[str] = Field(default_factory=list, description="objects in the order this person prefers them")
    reaction_s: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)] = 0.8
    reaction_sd: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = 0.2
    reach_speed: Annotated[float, Field(gt=0, le=3, allow_inf_nan=False)] = 0.6
    curvature: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)] = 0.08
    timing_noise: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.1
    answer: Literal[Decision, "random"] = "continue"
    answer_delay_s: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)] = 1.0
    script: list[HumanStep] = Field(default_factory=list)


# The simulated person's hand: a box this size (x, y, z in metres), built by ``world.hand`` and known to the
# person's own process (which must not import the simulator) so that it can keep the hand clear of objects.
HAND_SIZE: tuple[float, float, float] = (0.08, 0.04, 0.03)


class HumanSpec(Strict):
    """A person at the table: where they sit (x, y, yaw in degrees; the hand rests in front of them) and their
    policy."""

    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_-]{0,31}$")]
    base: Vec3
    policy: HumanPolicy = HumanPolicy()


class IntentSpec(Strict):
    """Intent recognition from the tracked hand: how robots observe it and when an approach counts as intent."""

    observation_noise: Annotated[float, Field(ge=0, le=0.1, allow_inf_nan=False)] = 0.005
    window_s: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = 0.4
    min_speed: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)] = 0.05
    max_angle_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)] = 35.0
    w_approach: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1.0
    w_angle: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1.0
    dialog_timeout_s: Annotated[float, Field(gt=0, le=600, allow_inf_nan=False)] = 8.0


class MetricSpec(Strict):
    """Activation potential = w_distance * (1 / distance) + w_grasp * grasp_score; with distance-and-grasp a
    score under ``min_grasp_score`` means the robot cannot grasp the object (single noisy frames give a few
    points to objects too wide for the jaws)."""

    w_distance: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1.0
    w_grasp: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.02
    min_grasp_score: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 20.0
    mode: Literal["distance", "distance-and-grasp"] = "distance"


class FaultSpec(Strict):
    """Faults every process of this scenario injects into what it publishes, unless its command line sets its own:
    added latency (ms) with uniform jitter, loss, duplication and reordering probabilities, on ``keys`` (Zenoh key
    expressions; empty: all team traffic). The process's ``--seed`` seeds them."""

    latency_ms: Annotated[float, Field(ge=0, le=10_000, allow_inf_nan=False)] = 0.0
    jitter_ms: Annotated[float, Field(ge=0, le=10_000, allow_inf_nan=False)] = 0.0
    loss: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    dup: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    reorder: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    keys: list[Annotated[str, Field(min_length=1)]] = Field(default_factory=list)


class WorldSpec(Strict):
    """The table (pybullet_data's table.urdf, scaled), how close to its goal a placed object must end up, and
    how long (simulated seconds) an arm that has let go of an object waits there, risen, for its robot's next
    command before it goes home: the paper's robots chose their next object from where they had just put one
    down. 0 sends it home at once, out of a person's way."""

    table_position: Vec3 = (0.0, 0.0, 0.0)
    table_top: Positive = 0.625
    goal_tolerance: Positive = 0.05
    park_s: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)] = 0.0


class Scenario(Strict):
    """A whole scenario file."""

    name: str
    description: str = ""
    world: WorldSpec = WorldSpec()
    objects: dict[str, ObjectSpec]
    teammates: list[TeammateSpec]
    humans: list[HumanSpec] = Field(default_factory=list)
    intent: IntentSpec = IntentSpec()
    metric: MetricSpec = MetricSpec()
    faults: FaultSpec = FaultSpec()
    task: TaskNode

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        seen: dict[str, str] = {}
        for path, node in self.task.walk():
            if node.label in seen:
                raise _FieldProblem(f"{path}.name", f"duplicate node name {node.label!r} (also at {seen[node.label]})")
            seen[node.label] = path
            if node.type == "PLACE" and node.object not in self.objects:
                raise _FieldProblem(f"{path}.object", f"no object {node.object!r} in objects")
        names = [t.name for t in self.teammates]
        for i, n in enumerate(names):
            if names.index(n) != i:
                raise _FieldProblem(f"teammates[{i}].name", f"duplicate teammate name {n!r}")
        for i, h in enumerate(self.humans):
            if h.name in names:
                raise _FieldProblem(f"humans[{i}].name", f"duplicate teammate name {h.name!r}")
            names.append(h.name)
            for j, obj in enumerate(h.policy.preferences):
                if obj not in self.objects:
                    raise _FieldProblem(f"humans[{i}].policy.preferences[{j}]", f"no object {obj!r} in objects")
            for j, step in enumerate(h.policy.script):
                if step.object not in self.objects:
                    raise _FieldProblem(f"humans[{i}].policy.script[{j}].object",
                                        f"no object {step.object!r} in objects")
        if not self.teammates:
            raise _FieldProblem("teammates", "a team needs at least one teammate")
        return self

    def behaviors(self) -> list[TaskNode]:
        return [n for _, n in self.task.walk() if n.type == "PLACE"]

    def human(self, name: str) -> HumanSpec:
        for h in self.humans:
            if h.name == name:
                return h
        raise KeyError(name)

    def robot(self, name: str) -> TeammateSpec:
        for t in self.teammates:
            if t.name == name:
                return t
        raise KeyError(name)


class _FieldProblem(ValueError):
    """A cross-field problem raised from a model validator, carrying the exact field path."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(problem)
        self.path = path
        self.problem = problem


class ScenarioError(Exception):
    """A scenario file could not be used; ``str()`` is one line: file, field path, problem."""

    def __init__(self, file: str, path: str, problem: str) -> None:
        self.file, self.path, self.problem = file, path, problem
        super().__init__(f"{file}: {path}: {problem}" if path else f"{file}: {problem}")


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("THEN", "AND", "OR", "PLACE") or str(part).startswith("function-"):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def parse_scenario(data: object, file: str = "<scenario>", root: Path | None = None) -> Scenario:
    """Validate already-parsed data as a scenario, raising ``ScenarioError`` on the first problem; a mesh file's
    relative path is looked for in ``root`` (the scenario file's folder) before pybullet_data."""
    if not isinstance(data, dict):
        raise ScenarioError(file, "", "the file must hold a mapping at the top level")
    try:
        return Scenario.model_validate(data, context={"root": root})
    except ValidationError as exc:
        err = exc.errors()[0]
        ctx_err = (err.get("ctx") or {}).get("error")
        if isinstance(ctx_err, _FieldProblem):
            where = ".".join(part for part in (_loc(err["loc"]), ctx_err.path) if part)
            raise ScenarioError(file, _one_line(where), _one_line(ctx_err.problem)) from None
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "literal_error" and err["loc"] and err["loc"][-1] == "type":
            msg = f"unknown node type {err.get('input')!r}; expected one of THEN, AND, OR, PLACE"
        raise ScenarioError(file, _one_line(_loc(err["loc"])), _one_line(msg)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(p), "", _one_line(exc.strerror or str(exc))) from None
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "", "not a UTF-8 text file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "not valid YAML"
        raise ScenarioError(str(p), where, _one_line(f"invalid YAML: {problem}")) from None
    except RecursionError:
        raise ScenarioError(str(p), "", "invalid YAML: nested too deeply") from None
    except ValueError as exc:  # a value YAML recognises but Python cannot build: a 5000-digit integer, 2001-13-01
        raise ScenarioError(str(p), "", _one_line(f"invalid YAML: {exc}")) from None
    return parse_scenario(data, str(p), p.parent)


SHIPPED = Path(__file__).resolve().parent


def resolve(name_or_path: str | None, default: str = "multi-robot-1") -> Path:
    """A scenario path from a file path or a shipped scenario's name (with or without .yaml)."""
    if name_or_path is None:
        name_or_path = default
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (SHIPPED / name_or_path, SHIPPED / f"{name_or_path}.yaml", SHIPPED / f"{p.name}.yaml"):
        if cand.exists():
            return cand
    return p
