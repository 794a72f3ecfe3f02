"""Arm models read from their robot descriptions: kinematic chain, joint limits, speeds and forces, the gripper's
drive and opening range, the grasp frame and the hand's geometry, for every ``model:`` a scenario may name.

What a URDF or SDF says is read from it (in a private DIRECT client, once per model); ``MODELS`` holds only what
the files do not say: which links are the pads and the palm, how the gripper's joints move together where the file
has no mimic tags, a home posture, the payload, and joint speeds where the file's are placeholders. Every other
module asks an ``ArmModel`` rather than assuming a Panda.

Grasp frame (``world.geometry``'s convention): where the description has a grasp-target link (the Panda's
``panda_grasptarget``) that link; otherwise derived with the jaws open: origin midway between the pads' nearest
points, y from the right pad to the left, z from the palm towards that midpoint. The jaws' opening is the pads'
gap less their gap when closed, so a gripper whose pad meshes overlap when shut still opens from zero.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
from numpy.typing import NDArray

from scenarios.schema import ARM_MODELS, MOBILE_MODELS, ArmModelName
from world.geometry import matrix_to_quat

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

# Drive values sampled between open and closed to map an opening (m) to joint targets.
_DRIVE_SAMPLES = 41


@dataclass(frozen=True, slots=True)
class ModelTable:
    """What a model's description does not say. ``drive`` lists (joint, multiplier) moved together by one drive
    value, ``open``/``closed`` its extremes; without ``drive`` the file's mimic tags on ``drive_joint`` give it.
    ``held`` gripper joints stay where the table puts them (passive tips, a flange the arm does not turn), driven
    at ``passive_force`` where the file gives a joint no force. ``pad_inset``: how far back from the pads' ends
    the grasp frame's origin lies (where on a finger its pad holds), for a description without a grasp target."""

    description: str
    hand_link: str
    pads: tuple[str, str]
    drive_joint: str
    open: float
    closed: float
    home: tuple[float, ...]
    payload_kg: float
    grasp_link: str | None = None
    drive: tuple[tuple[str, float], ...] = ()
    held: tuple[tuple[str, float], ...] = ()
    wrist_link: str | None = None
    joint_speed: tuple[float, ...] | None = None
    seeds: tuple[tuple[float, ...], ...] = ()
    passive_force: float = 20.0
    grip_force: float | None = None
    pad_inset: float = 0.015
    fitted_hand: bool = False
    mobile: MobileTable | None = None


@dataclass(frozen=True, slots=True)
class MobileTable:
    """A mobile base an arm rides on: its description, top speed (m/s, the maker's) and where on it the arm's
    column stands (forward, left of its centre, m)."""

    description: str
    speed: float
    mount: tuple[float, float] = (0.0, 0.0)


MODELS: dict[str, ModelTable] = {
    # Franka Emika Panda with its hand: payload 3 kg (Franka's datasheet).
    "panda": ModelTable(
        description="franka_panda/panda.urdf", hand_link="panda_hand", grasp_link="panda_grasptarget",
        pads=("panda_leftfinger", "panda_rightfinger"), drive_joint="panda_finger_joint1",
        drive=(("panda_finger_joint1", 1.0), ("panda_finger_joint2", 1.0)), open=0.04, closed=0.0,
        home=(0.0, -0.5, 0.0, -2.2, 0.0, 1.75, 0.785), wrist_link="panda_link7", payload_kg=3.0,
        seeds=((0.0, 0.2, 0.0, -1.6, 0.0, 1.8, 0.785), (0.0, 0.6, 0.0, -1.2, 0.0, 1.9, 0.785),
               (0.0, -0.2, 0.0, -2.6, 0.0, 2.6, 0.785)), fitted_hand=True,
    ),
    # KUKA LBR iiwa 7 R800 with pybullet's two-finger gripper: payload 7 kg; the SDF's 10 rad/s for every joint is
    # a placeholder, KUKA's datasheet gives 98, 98, 100, 130, 140, 180, 180 deg/s. The fingers turn opposite ways
    # (kuka.py), their tips are passive and held straight, the flange joint is held; squeezing at the SDF's 100 N m
    # the turning fingers pried a held can out of the weld, at 5 N m they hold it (tests/test_arm_models.py).
    "iiwa": ModelTable(
        description="kuka_iiwa/kuka_with_gripper2.sdf", hand_link="base_link",
        pads=("right_finger_tip", "left_finger_tip"), drive_joint="base_left_finger_joint",
        drive=(("base_left_finger_joint", -1.0), ("base_right_finger_joint", 1.0)), open=0.3, closed=0.0,
        held=(("gripper_to_arm", 0.0), ("left_base_tip_joint", 0.0), ("right_base_tip_joint", 0.0)),
        passive_force=100.0, grip_force=5.0,
        home=(0.0, 0.45, 0.0, -1.55, 0.0, 1.15, 0.0), wrist_link="lbr_iiwa_link_7", payload_kg=7.0,
        joint_speed=tuple(math.radians(d) for d in (98, 98, 100, 130, 140, 180, 180)),
        seeds=((0.0, 0.8, 0.0, -1.2, 0.0, 1.1, 0.0), (0.0, 0.2, 0.0, -1.9, 0.0, 1.0, 0.0)),
    ),
    # UFactory xArm6 with the xArm gripper: payload 5 kg (UFactory's datasheet); its six gripper joints follow
    # drive_joint by the URDF's mimic tags.
    "xarm6": ModelTable(
        description="xarm/xarm6_with_gripper.urdf", hand_link="xarm_gripper_base_link",
        pads=("left_finger", "right_finger"), drive_joint="drive_joint", open=0.0, closed=0.85,
        home=(0.0, -0.6, -0.6, 0.0, 1.2, 0.0), wrist_link="link6", payload_kg=5.0,
        seeds=((0.0, 0.0, -0.9, 0.0, 0.9, 0.0), (0.0, -0.9, -0.3, 0.0, 1.2, 0.0)),
    ),
}
# The panda on a column on a Clearpath Husky (top speed 1.0 m/s, Clearpath's datasheet), its base at table height,
# the column 0.2 m off the middle towards the table side, inside the top plate.
MODELS["husky-panda"] = replace(
    MODELS["panda"], mobile=MobileTable(description="husky/husky.urdf", speed=1.0, mount=(0.0, 0.2)))
assert set(MODELS) == set(ARM_MODELS), "every model the schema allows has a table"
assert {n for n, t in MODELS.items() if t.mobile} == set(MOBILE_MODELS), "the schema knows which models drive"


@dataclass(frozen=True, slots=True)
class HandGeometry:
    """The gripper as boxes in the grasp frame with the jaws open (half extents, centres; metres): the pads
    and the palm, and the wrist behind it, measured from the links' collision shapes. The palm's front is where an
    object between the jaws meets the hand: nearer than the palm link where the fingers close in before it."""

    max_opening: float
    finger_width: float
    finger_thickness: float
    pad_depth: float
    fingertip: float
    palm_front: float
    palm_width: float
    palm_thickness: float
    palm_depth: float
    wrist_thickness: float
    wrist_width: float
    wrist_depth: float


@dataclass(frozen=True)
class ArmModel:
    """One arm model as its description has it: joint indices, limits, speeds and forces, the gripper's joints and
    how an opening maps to their targets, the grasp frame (``frame_link`` and ``frame_offset``) and the hand."""

    name: str
    table: ModelTable
    arm_joints: tuple[int, ...]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    max_force: tuple[float, ...]
    max_speed: tuple[float, ...]
    gripper_joints: tuple[int, ...]
    gripper_multipliers: tuple[float, ...]
    gripper_held: tuple[float | None, ...]
    gripper_force: tuple[float, ...]
    pad_links: tuple[int, int]
    finger_links: tuple[tuple[int, ...], tuple[int, ...]]
    hand_link: int
    frame_link: int
    frame_offset: tuple[Vec3, Quat]
    movable: tuple[int, ...]
    drive_values: NDArray[np.float64]
    openings: NDArray[np.float64]
    hand: HandGeometry
    shoulder: Vec3
    wrist_back: float
    wrist_reach: float
    link_names: dict[int, str] = field(default_factory=dict)

    @property
    def home(self) -> tuple[float, ...]:
        return self.table.home

    @property
    def seeds(self) -> tuple[tuple[float, ...], ...]:
        """IK seeds: home first, then postures covering the rest of the reach."""
        return (self.table.home, *self.table.seeds)

    @property
    def payload_kg(self) -> float:
        return self.table.payload_kg

    @property
    def max_opening(self) -> float:
        return self.hand.max_opening

    @property
    def slowest_joint(self) -> float:
        """rad/s of the arm's slowest joint: a joint move is paced by it."""
        return min(self.max_speed)

    def drive_for(self, opening: float) -> float:
        """The drive value opening the jaws to ``opening`` m (clamped to the gripper's range)."""
        w = float(np.clip(opening, 0.0, self.max_opening))
        return float(np.interp(w, self.openings, self.drive_values))

    def gripper_targets(self, opening: float) -> list[float]:
        """Targets for every ``gripper_joints`` entry to open the jaws to ``opening`` m."""
        d = self.drive_for(opening)
        return [h if h is not None else m * d
                for m, h in zip(self.gripper_multipliers, self.gripper_held, strict=True)]

    def dof_positions(self, q: Sequence[float], opening: float) -> list[float]:
        """Every movable joint's position (pybullet's Jacobian wants them all), arm at ``q``, jaws at ``opening``."""
        at = dict(zip(self.arm_joints, q, strict=True))
        at.update(zip(self.gripper_joints, self.gripper_targets(opening), strict=True))
        return [float(at.get(j, 0.0)) for j in self.movable]


def load(client: int, model: str, position: Sequence[float], orientation: Sequence[float],
         description: str | None = None) -> int:
    """The model's body in ``client``, its base fixed at ``position``/``orientation`` (an SDF's base is made
    static, since pybullet's SDF loader has no fixed base). ``description`` replaces the table's file (a copy
    drawn with other meshes, ``world.mirror``)."""
    table = MODELS[model]
    path = description or table.description
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    if path.endswith(".sdf"):
        body = p.loadSDF(path, physicsClientId=client)[0]
        # pybullet poses an SDF body by its base's centre of mass: put the base link's frame at ``position``
        com_pos, com_orn = p.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
        at = p.multiplyTransforms(list(position), list(orientation), com_pos, com_orn)
        p.resetBasePositionAndOrientation(body, at[0], at[1], physicsClientId=client)
        p.changeDynamics(body, -1, mass=0.0, physicsClientId=client)
        return int(body)
    return int(p.loadURDF(path, list(position), list(orientation), useFixedBase=True,
                          flags=p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES, physicsClientId=client))


def _mimics(description: str, drive_joint: str) -> tuple[tuple[str, float], ...]:
    """(joint, multiplier) of ``drive_joint`` and of every joint the URDF says mimics it."""
    root = ET.parse(Path(pybullet_data.getDataPath()) / description).getroot()
    out = [(drive_joint, 1.0)]
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None and mimic.get("joint") == drive_joint:
            out.append((str(joint.get("name")), float(mimic.get("multiplier", "1"))))
    return tuple(out)


def _link_box(client: int, body: int, link: int) -> NDArray[np.float64]:
    lo, hi = p.getAABB(body, link, physicsClientId=client)
    return np.array([lo, hi], dtype=float)


def _boxes_in(client: int, body: int, links: Sequence[int], frame: tuple[Sequence[float], Sequence[float]]
              ) -> list[NDArray[np.float64]]:
    """The links' axis-aligned bounds in ``frame`` (a world pose): the body's base moved for a moment so that
    ``frame`` is the world's, then put back."""
    base = p.getBasePositionAndOrientation(body, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(frame[0], frame[1])
    moved = p.multiplyTransforms(inv_pos, inv_orn, base[0], base[1])
    p.resetBasePositionAndOrientation(body, moved[0], moved[1], physicsClientId=client)
    boxes = [_link_box(client, body, link) for link in links]
    p.resetBasePositionAndOrientation(body, base[0], base[1], physicsClientId=client)
    return boxes


def _own_box(client: int, body: int, link: int) -> NDArray[np.float64]:
    """A link's bounds in its own frame (a round wrist turned about the approach axis is not widened by the turn)."""
    ls = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    return _boxes_in(client, body, [link], (ls[4], ls[5]))[0]


def through_offset(table: ModelTable, offset: tuple[Sequence[float], Sequence[float]], position: Sequence[float],
                   orientation: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The grasp frame given its frame link's pose: the link itself where the description has a grasp target,
    else the link's pose carried through ``offset``."""
    if table.grasp_link:
        return tuple(position), tuple(orientation)
    pos, orn = p.multiplyTransforms(position, orientation, offset[0], offset[1])
    return tuple(pos), tuple(orn)


@functools.cache
def arm_model(name: ArmModelName | str) -> ArmModel:
    """The model ``name`` as measured from its description (cached: measured once per process)."""
    table = MODELS[name]
    cid = p.connect(p.DIRECT)
    try:
        return _measure(cid, name, table)
    finally:
        p.disconnect(cid)


def _measure(cid: int, name: str, table: ModelTable) -> ArmModel:
    body = load(cid, name, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    info = [p.getJointInfo(body, j, physicsClientId=cid) for j in range(p.getNumJoints(body, physicsClientId=cid))]
    joint = {i[1].decode(): i[0] for i in info}
    link = {i[12].decode(): i[0] for i in info}
    names = {i[0]: i[12].decode() for i in info}
    hand_link = link[table.hand_link]
    drive = table.drive or _mimics(table.description, table.drive_joint)
    gripper = [(joint[j], m, None) for j, m in drive] + [(joint[j], 0.0, v) for j, v in table.held]
    gripper_ids = {g[0] for g in gripper}
    movable = tuple(i[0] for i in info if i[2] != p.JOINT_FIXED)
    # the arm: every movable joint on the chain from the base to the hand that is not the gripper's
    chain: list[int] = []
    at = hand_link
    while at >= 0:
        if info[at][2] != p.JOINT_FIXED and at not in gripper_ids:
            chain.append(at)
        at = info[at][16]
    arm = tuple(reversed(chain))
    if len(arm) != len(table.home):
        raise ValueError(f"{name}: {len(arm)} arm joints in {table.description}, home has {len(table.home)}")
    lower = np.array([info[j][8] for j in arm], dtype=float)
    upper = np.array([info[j][9] for j in arm], dtype=float)
    force = tuple(float(info[j][10]) for j in arm)
    speed = table.joint_speed or tuple(float(info[j][11]) for j in arm)
    pads = (link[table.pads[0]], link[table.pads[1]])

    def finger(pad: int) -> tuple[int, ...]:
        """The pad's link and each link between it and the hand: what touches an object when the jaws close."""
        out, at = [], pad
        while at >= 0 and at != hand_link:
            out.append(at)
            at = info[at][16]
        return tuple(out)

    def pose_arm(drive_value: float) -> None:
        for j, q in zip(arm, table.home, strict=True):
            p.resetJointState(body, j, q, physicsClientId=cid)
        for j, m, held in gripper:
            p.resetJointState(body, j, held if held is not None else m * drive_value, physicsClientId=cid)

    def gap() -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        p.performCollisionDetection(physicsClientId=cid)
        near = min(p.getClosestPoints(body, body, 1.0, pads[0], pads[1], physicsClientId=cid), key=lambda c: c[8])
        return float(near[8]), np.asarray(near[5], dtype=float), np.asarray(near[6], dtype=float)

    drive_values = np.linspace(table.closed, table.open, _DRIVE_SAMPLES)
    gaps = []
    for d in drive_values:
        pose_arm(float(d))
        gaps.append(gap()[0])
    openings = np.maximum.accumulate(np.asarray(gaps) - gaps[0])
    if openings[-1] <= 0.0:
        raise ValueError(f"{name}: the pads {table.pads} do not part between drive {table.closed} and {table.open}")

    pose_arm(table.open)
    world_frame = _grasp_frame(cid, body, table, link, hand_link, gap)
    frame_link = link[table.grasp_link] if table.grasp_link else hand_link
    ls = p.getLinkState(body, frame_link, computeForwardKinematics=True, physicsClientId=cid)
    inv_pos, inv_orn = p.invertTransform(ls[4], ls[5])
    offset_pos, offset_orn = p.multiplyTransforms(inv_pos, inv_orn, world_frame[0], world_frame[1])
    shoulder, wrist_back, wrist_reach = _reach(cid, body, arm, link, table, frame_link, (offset_pos, offset_orn))
    pose_arm(table.open)
    hand = _hand_geometry(cid, body, table, link, pads, hand_link, world_frame, float(openings[-1]))
    return ArmModel(
        name=name, table=table, arm_joints=arm, lower=lower, upper=upper, max_force=force, max_speed=speed,
        gripper_joints=tuple(g[0] for g in gripper), gripper_multipliers=tuple(g[1] for g in gripper),
        gripper_held=tuple(g[2] for g in gripper),
        gripper_force=tuple((table.grip_force or float(info[g[0]][10])) if g[2] is None
                            else float(info[g[0]][10]) or table.passive_force for g in gripper),
        pad_links=pads, finger_links=(finger(pads[0]), finger(pads[1])), hand_link=hand_link, frame_link=frame_link,
        frame_offset=((offset_pos[0], offset_pos[1], offset_pos[2]),
                      (offset_orn[0], offset_orn[1], offset_orn[2], offset_orn[3])),
        movable=movable, drive_values=drive_values, openings=openings, hand=hand, link_names=names,
        shoulder=shoulder, wrist_back=wrist_back, wrist_reach=wrist_reach,
    )


_REACH_SLACK = 0.005  # m added to the chain's sum of link offsets
_REACH_SAMPLES = 300  # random configurations the search for the wrist's farthest reach starts from
_REACH_CLIMB = 60  # hill-climbing steps from each of the best three
_REACH_MARGIN = 0.01  # m added to the farthest the search finds


def _reach(cid: int, body: int, arm: tuple[int, ...], link: dict[str, int], table: ModelTable, frame_link: int,
           offset: tuple[Sequence[float], Sequence[float]]) -> tuple[Vec3, float, float]:
    """The shoulder (the second arm joint's origin, base frame, base at the origin), how far behind the grasp
    frame along its approach the wrist link's origin lies, and the farthest that wrist point can get from the
    shoulder: the chain's link offsets from the shoulder to the wrist added up (each link's origin is a fixed
    distance from its parent's, so no configuration gets farther), a grasp whose wrist point is farther is out of
    reach, no IK asked."""
    shoulder_link = arm[1]
    wrist_link = link[table.wrist_link] if table.wrist_link else frame_link
    for j, v in zip(arm, table.home, strict=True):
        p.resetJointState(body, j, float(v), physicsClientId=cid)

    def origin(k: int) -> NDArray[np.float64]:
        return np.asarray(p.getLinkState(body, k, computeForwardKinematics=True, physicsClientId=cid)[4])

    f = p.getLinkState(body, frame_link, computeForwardKinematics=True, physicsClientId=cid)
    g_pos, g_orn = through_offset(table, offset, f[4], f[5])
    g, z = np.asarray(g_pos), np.asarray(p.getMatrixFromQuaternion(g_orn)).reshape(3, 3)[:, 2]
    w = origin(wrist_link)
    wrist_back = float(np.dot(g - w, z))
    farthest = float(np.linalg.norm(g - wrist_back * z - w))  # the wrist point from the wrist link's origin
    at = wrist_link
    while at != shoulder_link:
        parent = p.getJointInfo(body, at, physicsClientId=cid)[16]
        if parent < 0:
            raise ValueError(f"{table.description}: the wrist link does not hang from the shoulder")
        farthest += float(np.linalg.norm(origin(at) - origin(parent)))
        at = parent
    sh = origin(shoulder_link)
    return (float(sh[0]), float(sh[1]), float(sh[2])), wrist_back, min(
        farthest + _REACH_SLACK, _searched_reach(cid, body, arm, table, frame_link, offset, wrist_back, sh))


def _searched_reach(cid: int, body: int, arm: tuple[int, ...], table: ModelTable, frame_link: int,
                    offset: tuple[Sequence[float], Sequence[float]], wrist_back: float, shoulder: NDArray[np.float64]
                    ) -> float:
    """The wrist point's farthest from the shoulder found by search (random configurations, then hill climbing
    from the best), plus a margin: tighter than the chain's sum where elbow offsets keep the links from lining up
    (the panda's, by 8 cm), so fewer grasps need IK to be found out of reach."""
    rng = np.random.default_rng(0)
    lo = np.array([max(p.getJointInfo(body, j, physicsClientId=cid)[8], -math.pi) for j in arm])
    hi = np.array([min(p.getJointInfo(body, j, physicsClientId=cid)[9], math.pi) for j in arm])
    hi = np.where(hi > lo, hi, lo + 2 * math.pi)  # continuous joints (lower > upper in pybullet)

    def far(q: NDArray[np.float64]) -> float:
        for j, v in zip(arm, q, strict=True):
            p.resetJointState(body, j, float(v), physicsClientId=cid)
        f = p.getLinkState(body, frame_link, computeForwardKinematics=True, physicsClientId=cid)
        g_pos, g_orn = through_offset(table, offset, f[4], f[5])
        z = np.asarray(p.getMatrixFromQuaternion(g_orn)).reshape(3, 3)[:, 2]
        return float(np.linalg.norm(np.asarray(g_pos) - wrist_back * z - shoulder))

    samples = [rng.uniform(lo, hi) for _ in range(_REACH_SAMPLES)]
    best = sorted(samples, key=far, reverse=True)[:3]
    found = 0.0
    for q in best:
        here, step = far(q), 0.3
        for _ in range(_REACH_CLIMB):
            trial = np.clip(q + rng.normal(0.0, step, len(q)), lo, hi)
            if (there := far(trial)) > here:
                q, here = trial, there
            else:
                step = max(step * 0.93, 0.01)
        found = max(found, here)
    return found + _REACH_MARGIN


Gap = Callable[[], tuple[float, NDArray[np.float64], NDArray[np.float64]]]


def _grasp_frame(cid: int, body: int, table: ModelTable, link: dict[str, int], hand_link: int, gap: Gap
                 ) -> tuple[Vec3, Quat]:
    """The grasp frame in the world (position, quaternion) with the jaws open: the description's grasp-target
    link, or z along the palm's axis that points between the pads, y from the second pad to the first, and the
    origin midway between the pads, ``pad_inset`` back from their ends."""
    if table.grasp_link:
        ls = p.getLinkState(body, link[table.grasp_link], computeForwardKinematics=True, physicsClientId=cid)
        return (ls[4][0], ls[4][1], ls[4][2]), (ls[5][0], ls[5][1], ls[5][2], ls[5][3])
    _, on_left, on_right = gap()
    hand = p.getLinkState(body, hand_link, computeForwardKinematics=True, physicsClientId=cid)
    palm, axes = np.asarray(hand[4]), np.asarray(p.getMatrixFromQuaternion(hand[5])).reshape(3, 3)
    towards = (on_left + on_right) / 2.0 - palm
    along = axes.T @ towards
    k = int(np.argmax(np.abs(along)))
    z = axes[:, k] * math.copysign(1.0, float(along[k]))
    y = on_left - on_right
    y -= z * float(np.dot(y, z))
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    # the pads in the palm's frame (base moved so that it is the world's): where they end along z, their middle
    boxes = _boxes_in(cid, body, [link[name] for name in table.pads], (hand[4], hand[5]))
    local_z = axes.T @ z
    ends = max(float(np.max(box @ local_z)) for box in boxes)  # rows lo, hi: the end is a corner along +-axis k
    middle = np.mean([box.mean(axis=0) for box in boxes], axis=0)
    local = middle - local_z * float(np.dot(middle, local_z)) + local_z * (ends - table.pad_inset)
    centre = palm + axes @ local
    q = matrix_to_quat(np.column_stack([x, y, z]))
    return (float(centre[0]), float(centre[1]), float(centre[2])), (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


_THROAT_INSET = 0.002  # m inside each open jaw: the widest object the jaws take (the grasp module keeps 3 mm spare)
_THROAT_RAYS = 21  # across the opening, on each of three lines across the pads' width
_THROAT_REACH = 0.5  # m back from the fingertips the rays look


def _throat(cid: int, body: int, pads: tuple[int, int], frame: tuple[Vec3, Quat], opening: float,
            finger_width: float, fingertip: float) -> float:
    """How far behind the grasp frame an object as wide as the open jaws take first meets the hand: rays from the
    fingertips straight back along the approach, across the opening, those meeting a pad first left out (the jaws
    hold the object there). The palm, or nearer where the fingers close in before it: the iiwa's finger bases slant
    in to meet at its palm, and an object pushed in as far as its palm wedges between them, prying them open."""
    at = np.asarray(frame[0], dtype=float)
    axes = np.asarray(p.getMatrixFromQuaternion(frame[1]), dtype=float).reshape(3, 3)
    x, y, z = axes[:, 0], axes[:, 1], axes[:, 2]
    half = opening / 2.0 - _THROAT_INSET
    starts = [at + z * fingertip + y * s * half + x * d * finger_width
              for s in np.linspace(-1.0, 1.0, _THROAT_RAYS) for d in (-0.5, 0.0, 0.5)]
    hits = p.rayTestBatch([s.tolist() for s in starts], [(s - z * _THROAT_REACH).tolist() for s in starts],
                          physicsClientId=cid)
    depths = [float(np.dot(at - np.asarray(h[3]), z)) for h in hits if h[0] == body and h[1] not in pads]
    return min(depths, default=math.inf)


def _hand_geometry(cid: int, body: int, table: ModelTable, link: dict[str, int], pads: tuple[int, int],
                   hand_link: int, frame: tuple[Vec3, Quat], opening: float) -> HandGeometry:
    """Boxes of the pads, palm and wrist in the grasp frame, each link's axis-aligned bounds there (conservative for
    a link turned within the frame); the wrist's in its own frame. Where the fingers close in before the palm link
    (``_throat``), the palm box starts there, as wide as the open fingers at least, which it stands for."""
    left, right, palm = _boxes_in(cid, body, [pads[0], pads[1], hand_link], frame)
    wrist = _own_box(cid, body, link[table.wrist_link]) if table.wrist_link else palm
    pad_ext = np.maximum(left[1] - left[0], right[1] - right[0])
    fingertip = float(max(left[1][2], right[1][2]))
    palm_front = float(-palm[1][2])
    palm_width = float(palm[1][1] - palm[0][1])
    throat = _throat(cid, body, pads, frame, opening, float(pad_ext[0]), fingertip)
    if throat < palm_front:
        palm_front, palm_width = throat, max(palm_width, opening + 2.0 * float(pad_ext[1]))
    return HandGeometry(
        max_opening=opening,
        finger_width=float(pad_ext[0]),
        finger_thickness=float(pad_ext[1]),
        pad_depth=float(min(pad_ext[2], 0.02)),
        fingertip=fingertip,
        palm_front=palm_front,
        palm_width=palm_width,
        palm_thickness=float(palm[1][0] - palm[0][0]),
        palm_depth=float(-palm_front - palm[0][2]),
        wrist_thickness=float(wrist[1][0] - wrist[0][0]),
        wrist_width=float(wrist[1][1] - wrist[0][1]),
        wrist_depth=float(wrist[1][2] - wrist[0][2]),
    )
