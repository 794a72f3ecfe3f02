"""Arm models read from their descriptions (``world.arms``): limits as the files give them, jaws that open as
measured, IK and the reach bound for every model, a pick-and-place of a cylinder by each in real physics, and the
payload filter."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Generator, Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from bus.messages import Pose
from grasping.candidates import HandModel
from grasping.filters import Reachability, within_payload
from grasping.grasp_log import zeroed_by
from grasping.hands import hand_for
from grasping.module import GraspScorer
from grasping.nominal import TOPDOWN_TABLE_CLEARANCE, nominal_grasp
from grasping.survey import Verdict
from scenarios.schema import ARM_MODELS, GripperSpec, Scenario, ScenarioError, load_scenario, parse_scenario
from tests.in_process import built_scene
from world.arms import MODELS, arm_model, load, through_offset
from world.geometry import frame_quat, quat_to_matrix, tilt_deg
from world.ik import IKSolver, orn_error
from world.motion import ArmMotion, MotionResult, run_to_end
from world.scene import Scene

SCENARIO: Scenario = load_scenario(Path(__file__).parent / "scenarios" / "arm-models.yaml")
# robot of each model in SCENARIO and the cylinder in front of it
PICKS = {"panda": ("franka", "tin"), "iiwa": ("kuka", "can"), "xarm6": ("ufactory", "jar")}


@pytest.fixture(scope="module")
def ik() -> Iterator[IKSolver]:
    solver = IKSolver(SCENARIO)
    yield solver
    solver.close()


def _pad_gap(model_name: str, opening: float) -> float:
    """The pads' gap less their gap when closed, measured in a fresh client with the jaws driven to ``opening``."""
    model = arm_model(model_name)
    cid = p.connect(p.DIRECT)
    try:
        body = load(cid, model_name, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))

        def gap(width: float) -> float:
            for j, q in zip(model.gripper_joints, model.gripper_targets(width), strict=True):
                p.resetJointState(body, j, q, physicsClientId=cid)
            p.performCollisionDetection(physicsClientId=cid)
            pts = p.getClosestPoints(body, body, 1.0, *model.pad_links, physicsClientId=cid)
            return min(c[8] for c in pts)

        return gap(opening) - gap(0.0)
    finally:
        p.disconnect(cid)


def test_every_model_the_schema_allows_has_a_table() -> None:
    assert set(MODELS) == set(ARM_MODELS) == {"panda", "iiwa", "xarm6", "husky-panda"}


def test_an_unknown_model_is_a_one_line_error_naming_the_field() -> None:
    data = SCENARIO.model_dump()
    data["teammates"][0]["model"] = "ur5"
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "team.yaml")
    message = str(err.value)
    assert "\n" not in message and "team.yaml" in message and "model" in message


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ["panda", "xarm6"])
def test_joint_limits_and_speeds_are_the_urdfs(name: str) -> None:
    model = arm_model(name)
    root = ET.parse(Path(pybullet_data.getDataPath()) / MODELS[name].description).getroot()
    joints = [j for j in root.iter("joint") if j.find("child") is not None]  # not a transmission's
    by_child = {j.find("child").get("link"): j.find("limit") for j in joints}  # type: ignore[union-attr]
    for i, j in enumerate(model.arm_joints):
        limit = by_child[model.link_names[j]]
        assert limit is not None
        assert model.lower[i] == pytest.approx(float(limit.get("lower", "nan")), abs=1e-4)
        assert model.upper[i] == pytest.approx(float(limit.get("upper", "nan")), abs=1e-4)
        assert model.max_speed[i] == pytest.approx(float(limit.get("velocity", "nan")), abs=1e-4)
    assert len(model.arm_joints) == len(model.home)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_the_jaws_open_as_far_as_the_model_says(name: str) -> None:
    model = arm_model(name)
    assert 0.06 < model.max_opening < 0.12
    for width in (0.02, 0.05, model.max_opening):
        assert _pad_gap(name, width) == pytest.approx(width, abs=0.0015)
    wide = GripperSpec(orientation="top-down", max_opening=0.2)
    assert hand_for(wide, name).max_opening == pytest.approx(model.max_opening)
    narrow = GripperSpec(orientation="top-down", max_opening=0.05)
    assert hand_for(narrow, name).max_opening == 0.05


@pytest.mark.timeout(60)
def test_the_panda_hand_boxes_agree_with_its_description() -> None:
    measured = arm_model("panda").hand
    boxes = HandModel(max_opening=0.08)
    assert measured.max_opening == pytest.approx(boxes.max_opening, abs=1e-4)
    assert measured.fingertip == pytest.approx(boxes.fingertip, abs=0.005)
    assert measured.palm_front == pytest.approx(boxes.palm_front, abs=0.005)
    assert measured.palm_width == pytest.approx(boxes.palm_width, abs=0.015)


@pytest.mark.timeout(60)
def test_derived_hands_differ_where_the_grippers_do() -> None:
    hands = {n: hand_for(GripperSpec(orientation="any", max_opening=0.2), n) for n in ("iiwa", "xarm6")}
    back = {n: h.palm_front + h.palm_depth for n, h in hands.items()}
    assert back["iiwa"] > back["xarm6"] + 0.05  # the iiwa's fingers are long, slanting in to its palm
    assert hands["iiwa"].max_opening > hands["xarm6"].max_opening + 0.01


def _hand_links_in(model_name: str, depth: float) -> list[str]:
    """The hand's links but the pads that a box as wide as the open jaws take (2 mm inside each), across the pads'
    width, from the fingertips to ``depth`` behind the grasp frame, would be inside (arm at home, jaws open)."""
    model = arm_model(model_name)
    cid = p.connect(p.DIRECT)
    try:
        body = load(cid, model_name, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        for j, q in zip(model.arm_joints, model.home, strict=True):
            p.resetJointState(body, j, q, physicsClientId=cid)
        for j, q in zip(model.gripper_joints, model.gripper_targets(model.max_opening), strict=True):
            p.resetJointState(body, j, q, physicsClientId=cid)
        s = p.getLinkState(body, model.frame_link, computeForwardKinematics=True, physicsClientId=cid)
        at, orn = through_offset(model.table, model.frame_offset, s[4], s[5])
        hand = model.hand
        half = (hand.finger_width / 2.0, model.max_opening / 2.0 - 0.002, (hand.fingertip + depth) / 2.0)
        centre, _ = p.multiplyTransforms(at, orn, (0.0, 0.0, (hand.fingertip - depth) / 2.0), (0.0, 0.0, 0.0, 1.0))
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        probe = p.createMultiBody(0.0, box, -1, centre, orn, physicsClientId=cid)
        p.performCollisionDetection(physicsClientId=cid)
        return sorted({model.link_names.get(c[4], "base") for c in p.getClosestPoints(
            probe, body, 0.0, physicsClientId=cid) if c[8] < -0.0005 and c[4] not in model.pad_links})
    finally:
        p.disconnect(cid)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_an_object_as_wide_as_the_jaws_fits_up_to_the_palm_front_and_meets_the_hand_behind(name: str) -> None:
    """``palm_front`` is where the hand stops an object between the jaws, the grasp module's push-in limit: the
    iiwa's finger bases slant in to its palm, and they, not its palm link 16 cm back, stop the object."""
    front = arm_model(name).hand.palm_front
    assert _hand_links_in(name, front - 0.002) == []
    assert _hand_links_in(name, front + 0.005) != []


@pytest.mark.timeout(120)
def test_the_iiwa_lets_go_of_a_tall_cylinder_pushed_into_its_hand_as_far_as_the_hand_model_lets() -> None:
    """The grasp module pushes a top-down hand in until its palm front nearly touches the object's top
    (``grasping.candidates``). Measured to the iiwa's palm link, that held a 13 cm jar 2 cm above the table: the
    slanting finger bases pried open on the way down and wedged it, it stayed between them when the jaws opened at
    the goal, and the arm took it home (bench_execution's iiwa set teapots down a third of a metre off)."""
    data = SCENARIO.model_dump()
    data["objects"]["jar"]["size"] = [0.06, 0.06, 0.13]
    tall = parse_scenario(data, "tall.yaml")
    spec, team, goal = tall.objects["jar"], tall.robot("kuka"), tall.objects["can"].goal
    with built_scene(tall) as (world, solver):
        cid, jar = world.client, world.objects["jar"]
        x, y = tall.objects["can"].start
        p.resetBasePositionAndOrientation(world.objects["can"], (3.0, 3.0, 0.1), (0.0, 0.0, 0.0, 1.0),
                                          physicsClientId=cid)
        p.resetBasePositionAndOrientation(jar, (x, y, world.table_top + spec.size[2] / 2 + 0.002),
                                          (0.0, 0.0, 0.0, 1.0), physicsClientId=cid)
        for _ in range(60):
            p.stepSimulation(physicsClientId=cid)
        pos, orn = p.getBasePositionAndOrientation(jar, physicsClientId=cid)
        hand = hand_for(team.gripper, "iiwa")
        deepest = world.table_top + spec.size[2] - hand.palm_front + hand.palm_margin
        nominal = nominal_grasp(pos, orn, spec, team.gripper, team.base, world.table_top)
        grasp = Pose(position=(pos[0], pos[1], max(deepest, world.table_top + TOPDOWN_TABLE_CLEARANCE)),
                     orientation=nominal.orientation)
        (result,) = run_to_end(world, [ArmMotion(world, solver, "kuka", "jar", grasp, goal).run()])
        at, _ = p.getBasePositionAndOrientation(jar, physicsClientId=cid)
    assert result.outcome == "placed", result.detail
    assert at[2] < world.table_top + spec.size[2] and math.hypot(at[0] - goal[0], at[1] - goal[1]) <= 0.01


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_ik_reaches_poses_the_arm_can_take_and_the_reach_bound_keeps_them(ik: IKSolver, name: str) -> None:
    robot = PICKS[name][0]
    model = ik.models[robot]
    rng = np.random.default_rng(3)
    home = np.asarray(model.home)
    solved = 0
    for _ in range(20):
        q = np.clip(home + rng.uniform(-0.4, 0.4, len(home)), model.lower, model.upper)
        pos, orn = ik.fk(robot, q)
        sol = ik.solve(robot, pos, orn, ik.seeds(robot))
        if sol is None:
            continue
        solved += 1
        got_pos, got_orn = ik.fk(robot, sol)
        assert np.linalg.norm(got_pos - pos) < 0.002 and orn_error(got_orn, orn) < 0.03
    assert solved >= 16, f"{name}: IK found {solved} of 20 poses the arm takes"
    reach = Reachability(ik, robot)
    poses = [ik.fk(robot, rng.uniform(np.maximum(model.lower, -math.pi), np.minimum(model.upper, math.pi)))
             for _ in range(300)]
    positions = np.array([pos for pos, _ in poses])
    rotations = np.array([quat_to_matrix(orn) for _, orn in poses])
    assert reach.within_reach(positions, rotations).all()
    assert not reach.within_reach(positions + np.array([0.0, 2.5, 0.0]), rotations).any()


@pytest.fixture
def scene() -> Iterator[tuple[Scene, IKSolver]]:
    with built_scene(SCENARIO) as built:
        yield built


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_each_model_picks_a_cylinder_and_places_it_upright_at_its_goal(
        scene: tuple[Scene, IKSolver], name: str) -> None:
    world, solver = scene
    robot, obj = PICKS[name]
    cid = world.client
    pos, orn = p.getBasePositionAndOrientation(world.objects[obj], physicsClientId=cid)
    team, spec = SCENARIO.robot(robot), SCENARIO.objects[obj]
    grasp = nominal_grasp(pos, orn, spec, team.gripper, team.base, world.table_top)
    motion = ArmMotion(world, solver, robot, obj, grasp, spec.goal)
    model = world.robots[robot].model
    rated = np.asarray(model.max_speed)
    ratios: list[float] = []  # each step, the fastest joint's speed over its rating

    def watched() -> Generator[None, None, MotionResult]:
        run = motion.run()
        while True:
            try:
                next(run)
            except StopIteration as stop:
                return stop.value
            v = [s[1] for s in p.getJointStates(world.robots[robot].body, list(model.arm_joints), physicsClientId=cid)]
            ratios.append(float(np.max(np.abs(v) / rated)))
            yield

    (result,) = run_to_end(world, [watched()])
    assert result.outcome == "placed", f"{name}: {result.detail}"
    at, _ = p.getBasePositionAndOrientation(world.objects[obj], physicsClientId=cid)
    assert math.hypot(at[0] - spec.goal[0], at[1] - spec.goal[1]) <= SCENARIO.world.goal_tolerance
    # paced by the model's own joint speeds (waypoints at JOINT_SPEED_SHARE of each rating): the joints keep to
    # their ratings but for the position motors' catching up after a waypoint, measured at up to 1.3x
    assert np.percentile(ratios, 90) <= 1.0 and max(ratios) <= 1.4, np.percentile(ratios, [50, 90, 98, 100])


@pytest.mark.timeout(60)
def test_an_object_heavier_than_the_payload_scores_zero_for_that_arm_only() -> None:
    data = SCENARIO.model_dump()
    data["objects"]["pot"]["mass"] = 5.5  # over the panda's 3 kg and the xArm6's 5 kg, within the iiwa's 7 kg
    heavy = parse_scenario(data, "heavy.yaml")
    assert within_payload(5.5, arm_model("iiwa").payload_kg) and not within_payload(5.5, arm_model("panda").payload_kg)
    base = Pose(position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0))
    verdicts = {}
    for robot in ("franka", "kuka", "ufactory"):
        scorer = GraspScorer(heavy, robot, reach=None)
        scorer.keep = 1
        verdicts[robot] = scorer._score_one("pot", None, False, None, base)
        assert scorer._score_one("tin", None, False, None, base).liftable  # light: scored (unseen here)
    assert [v.liftable for v in verdicts.values()] == [False, True, False]
    assert Verdict.of(verdicts["franka"]).why == "payload" and verdicts["franka"].score == 0.0
    assert Verdict.of(verdicts["kuka"]).why != "payload"
    scored = GraspScorer(heavy, "franka", reach=None)
    scored.keep = 1
    scored._score_one("pot", None, False, None, base)
    assert (zeroed_by(scored.passed["pot"], verdicts["franka"], heavy.robot("franka").gripper) or "").startswith(
        "payload")


def _lay_down(world: Scene, obj: str, yaw_deg: float, scenario: Scenario = SCENARIO) -> None:
    """``obj`` lying on its side where it stands, its axis ``yaw_deg`` from the world's y axis, at rest."""
    cid, body = world.client, world.objects[obj]
    x, y, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
    radius = scenario.objects[obj].size[0] / 2
    lying = p.getQuaternionFromEuler((math.pi / 2, 0.0, math.radians(yaw_deg)))
    p.resetBasePositionAndOrientation(body, (x, y, world.table_top + radius + 0.001), lying, physicsClientId=cid)
    for _ in range(240):
        p.stepSimulation(physicsClientId=cid)


def _across(world: Scene, obj: str) -> Pose:
    """A top-down grasp across a lying cylinder's middle, the jaws closing square to its axis."""
    pos, orn = p.getBasePositionAndOrientation(world.objects[obj], physicsClientId=world.client)
    axis = quat_to_matrix(orn)[:, 2]
    closing = np.cross(axis, [0.0, 0.0, 1.0])
    closing /= np.linalg.norm(closing)
    approach = np.array([0.0, 0.0, -1.0])
    return Pose(position=tuple(pos), orientation=frame_quat(np.cross(closing, approach), closing, approach))


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("robot", "obj", "yaw"), [("franka", "tin", 0.0), ("franka", "tin", 90.0),
                                                    ("ufactory", "jar", 0.0)])
def test_a_cylinder_lying_on_its_side_is_stood_up_at_its_goal(
        scene: tuple[Scene, IKSolver], robot: str, obj: str, yaw: float) -> None:
    world, solver = scene
    _lay_down(world, obj, yaw)
    body = world.objects[obj]
    assert tilt_deg(p.getBasePositionAndOrientation(body, physicsClientId=world.client)[1]) > 80
    (result,) = run_to_end(world, [ArmMotion(world, solver, robot, obj, _across(world, obj), SCENARIO.objects[obj].goal)
                                   .run()])
    assert result.outcome == "placed", result.detail
    at, orn = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    goal = SCENARIO.objects[obj].goal
    assert tilt_deg(orn) < 10 and math.hypot(at[0] - goal[0], at[1] - goal[1]) <= SCENARIO.world.goal_tolerance


def _as_boxes(names: tuple[str, ...]) -> Scenario:
    data = SCENARIO.model_dump()
    for name in names:
        data["objects"][name].update(shape="box", size=[0.05, 0.05, 0.09])
    return parse_scenario(data, "arm-models-boxes.yaml")


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("robot", "obj", "yaw"), [("franka", "tin", 90.0), ("ufactory", "jar", 0.0)])
def test_a_box_lying_on_a_side_is_stood_up_at_its_goal(robot: str, obj: str, yaw: float) -> None:
    """The same turn for a box: the axis it stood on is its height, whichever side it fell on."""
    boxes = _as_boxes(("tin", "jar"))
    with built_scene(boxes) as (world, solver):
        _lay_down(world, obj, yaw, boxes)
        body = world.objects[obj]
        assert tilt_deg(p.getBasePositionAndOrientation(body, physicsClientId=world.client)[1]) > 80
        goal = boxes.objects[obj].goal
        (result,) = run_to_end(world, [ArmMotion(world, solver, robot, obj, _across(world, obj), goal).run()])
        at, orn = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
    assert result.outcome == "placed", result.detail
    assert tilt_deg(orn) < 10 and math.hypot(at[0] - goal[0], at[1] - goal[1]) <= boxes.world.goal_tolerance


# A lying mug, a mesh (pybullet_data's objects/mug.urdf at 0.7, 7.4 cm tall upright), rolled onto its side with its
# handle level; grasped this far from its middle towards its rim, the hand holds it 5.7 cm up once it stands
ABOVE_MIDDLE_M = 0.02


@pytest.mark.timeout(120)
def test_a_mesh_lying_on_its_side_is_stood_up_at_its_goal() -> None:
    """The turn of a lying cylinder for a mesh: the mug, rolled onto its side, is stood up at its goal by the Panda
    grasped across it above its middle. Grasped across its middle, the hand that holds it upright would be 3.7 cm
    above the table, in it: the planner refuses that before the arm moves."""
    data = SCENARIO.model_dump()
    data["objects"]["tin"] = {"shape": "mesh", "mesh": "objects/mug.urdf", "scale": 0.7, "mass": 0.2,
                              "start": [-0.45, -0.25], "goal": [-0.30, -0.20]}
    mugs = parse_scenario(data, "arm-models-mug.yaml")
    goal = mugs.objects["tin"].goal
    with built_scene(mugs) as (world, solver):
        cid, body = world.client, world.objects["tin"]
        x, y, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
        side = p.getQuaternionFromEuler((0.0, math.pi / 2, 0.0))
        p.resetBasePositionAndOrientation(body, (x, y, world.table_top + 0.05), side, physicsClientId=cid)
        for _ in range(480):
            p.stepSimulation(physicsClientId=cid)
        orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
        assert tilt_deg(orn) > 80
        middle = _across(world, "tin")
        (refused,) = run_to_end(world, [ArmMotion(world, solver, "franka", "tin", middle, goal).run()])
        assert refused.outcome == "refused", refused.detail
        middle, orn = _across(world, "tin"), p.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
        rim = Pose(position=tuple(np.add(middle.position, ABOVE_MIDDLE_M * quat_to_matrix(orn)[:, 2]).tolist()),
                   orientation=middle.orientation)
        (result,) = run_to_end(world, [ArmMotion(world, solver, "franka", "tin", rim, goal).run()])
        at, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
    assert result.outcome == "placed", result.detail
    assert tilt_deg(orn) < 10 and math.hypot(at[0] - goal[0], at[1] - goal[1]) <= mugs.world.goal_tolerance


@pytest.mark.timeout(120)
def test_an_arm_that_cannot_stand_it_up_is_refused_before_it_moves(scene: tuple[Scene, IKSolver]) -> None:
    """The planner plans the turn with the rest of the pick-and-place: the iiwa reaches the lying can's grasp but
    not the carry that stands it up, and never sets out."""
    world, solver = scene
    _lay_down(world, "can", 0.0)
    (result,) = run_to_end(world, [ArmMotion(world, solver, "kuka", "can", _across(world, "can"),
                                             SCENARIO.objects["can"].goal).run()])
    assert result.outcome == "refused" and result.steps == 0, result.detail
    assert tilt_deg(p.getBasePositionAndOrientation(world.objects["can"], physicsClientId=world.client)[1]) > 80


@pytest.mark.timeout(180)
def test_a_lying_object_scores_for_the_arms_that_can_stand_it_up_only() -> None:
    """The grasp module's reachability filter plans the same turn the arm would: the xArm6 stands the lying jar
    up, the iiwa cannot, and each module says so."""
    from grasping.survey import Survey

    with Survey(SCENARIO) as survey:
        _lay_down(survey.scene, "jar", 90.0)
        able = {robot: survey._score(robot, only=["jar"])["jar"] for robot in ("ufactory", "kuka")}
    assert able["ufactory"].score > 0, able
    assert able["kuka"].score == 0 and able["kuka"].why == "unreachable", able
