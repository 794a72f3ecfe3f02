"""The mobile manipulator (``model: husky-panda``) in physics: it drives round the table to a station and places
an object from there, its base never touching the table or another robot's base on the way, and the grasp
module and the robot judge the object from that same station."""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator

import numpy as np
import pybullet as p
import pytest

from bus.messages import EffectorState, Pose, WorldState
from grasping.nominal import nominal_grasp
from scenarios.schema import Scenario, load_scenario, resolve
from tests.in_process import built_scene
from world.ik import IKSolver
from world.mobile import Stations, place, plan_drive
from world.motion import ArmMotion, MotionResult, run_to_end
from world.scene import Scene

SCENARIO: Scenario = load_scenario(resolve("mixed-team"))
ROBOT = "husky"


@pytest.fixture
def world() -> Iterator[tuple[Scene, IKSolver]]:
    with built_scene(SCENARIO) as built:
        yield built


def _state(scene: Scene) -> WorldState:
    cid = scene.client
    objects = {n: Pose(position=pos, orientation=orn) for n, b in scene.objects.items()
               for pos, orn in [p.getBasePositionAndOrientation(b, physicsClientId=cid)]}
    effectors = {}
    for name, r in scene.robots.items():
        base = None
        if r.mobile is not None:
            at = p.getBasePositionAndOrientation(r.mobile.chassis, physicsClientId=cid)
            base = Pose(position=at[0], orientation=at[1])
        effectors[name] = EffectorState(pose=Pose(position=(0, 0, 1), orientation=(0, 0, 0, 1)), base=base)
    return WorldState(seq=1, sim_time=0.0, objects=objects, effectors=effectors)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("obj", "start"), [("orange", (0.5, 0.9))])  # round the table's +x end
def test_the_husky_drives_to_a_station_and_places_the_object_touching_no_table_or_base(
        world: tuple[Scene, IKSolver], obj: str, start: tuple[float, float]) -> None:
    scene, ik = world
    cid = scene.client
    robot = scene.robots[ROBOT]
    assert robot.mobile is not None
    place(scene, robot, robot.mobile, robot.mobile.ring.project(*start))  # somewhere it must drive from
    ik.move_base(ROBOT, robot.base_position, robot.base_orientation)
    spec = SCENARIO.objects[obj]
    pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=cid)
    seen_from = Stations(SCENARIO, ROBOT).find(_state(scene), pos[:2], spec.goal)  # as the robot's processes see it
    path = plan_drive(scene, robot, pos[:2], spec.goal)
    assert path is not None and seen_from is not None
    assert seen_from.u == pytest.approx(path[-1] % robot.mobile.ring.length, abs=0.02)
    set_off = robot.mobile.u
    x, y, yaw = Stations(SCENARIO, ROBOT).base_triple(path[-1])
    grasp = nominal_grasp(pos, orn, spec, SCENARIO.robot(ROBOT).gripper, (x, y, yaw), scene.table_top)
    motion = ArmMotion(scene, ik, ROBOT, obj, grasp, spec.goal)
    fixed = [r.body for n, r in scene.robots.items() if n != ROBOT]
    chassis = robot.mobile.chassis
    touched: list[str] = []

    def watched() -> Generator[None, None, MotionResult]:
        run = motion.run()
        while True:
            try:
                next(run)
            except StopIteration as stop:
                return stop.value
            p.performCollisionDetection(physicsClientId=cid)
            if p.getClosestPoints(chassis, scene.table, 0.02, physicsClientId=cid):
                touched.append("table")
            for body in fixed:
                if p.getClosestPoints(chassis, body, 0.02, linkIndexB=-1, physicsClientId=cid):
                    touched.append(f"base {body}")
            yield

    (result,) = run_to_end(scene, [watched()])
    assert not touched, touched[:3]
    assert result.outcome == "placed", result.detail
    assert abs(robot.mobile.u - set_off) > 0.3, "it drove"
    at, _ = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=cid)
    assert math.hypot(at[0] - spec.goal[0], at[1] - spec.goal[1]) <= SCENARIO.world.goal_tolerance
    assert np.allclose(robot.base_position[:2], Stations(SCENARIO, ROBOT).arm_base(robot.mobile.u)[0][:2])


@pytest.mark.timeout(60)
def test_an_object_no_station_reaches_is_refused_before_the_base_moves(world: tuple[Scene, IKSolver]) -> None:
    scene, ik = world
    robot = scene.robots[ROBOT]
    assert robot.mobile is not None
    start = robot.mobile.u
    spec = SCENARIO.objects["cup"]  # at the far end of the table, between the fixed arms
    pos, orn = p.getBasePositionAndOrientation(scene.objects["cup"], physicsClientId=scene.client)
    grasp = nominal_grasp(pos, orn, spec, SCENARIO.robot(ROBOT).gripper, SCENARIO.robot(ROBOT).base, scene.table_top)
    (result,) = run_to_end(scene, [ArmMotion(scene, ik, ROBOT, "cup", grasp, spec.goal).run()])
    assert result.outcome == "refused" and "no station" in result.detail
    assert robot.mobile.u == start
