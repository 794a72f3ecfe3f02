"""Pick-and-place in the multi-robot-1 scene, driven directly (no bus): outcomes come from contact physics."""

from __future__ import annotations

import math
from collections.abc import Generator, Iterator

import pybullet as p
import pytest

from bus.messages import Pose
from grasping.nominal import nominal_grasp
from scenarios.goals import at_goal, tilt_deg
from scenarios.schema import Scenario, load_scenario, resolve
from tests.in_process import built_scene
from world.motion import ArmMotion, IKSolver, MotionResult, pick_and_place, run_to_end
from world.scene import Scene, restore

SCENARIO: Scenario = load_scenario(resolve("multi-robot-1"))
ALL = list(SCENARIO.objects)
PR2_OK = ["cup", "sugar", "teapot", "burger"]
PR2_TOO_WIDE = ["sandwich", "orange"]


@pytest.fixture
def world() -> Iterator[tuple[Scene, IKSolver]]:
    with built_scene(SCENARIO) as built:
        yield built


def _motion(scene: Scene, ik: IKSolver, robot: str, obj: str) -> Generator[None, None, MotionResult]:
    pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
    team = SCENARIO.robot(robot)
    spec = SCENARIO.objects[obj]
    grasp = nominal_grasp(pos, orn, spec, team.gripper, team.base, scene.table_top)
    return pick_and_place(scene, ik, robot, obj, grasp, (*spec.goal, scene.table_top))


def _alone(scene: Scene, *keep: str) -> None:
    """Park every object but ``keep`` on the floor far from the table: the arm plans around objects it would
    hit, and these tests are about what it can do with one object."""
    for i, (name, body) in enumerate(scene.objects.items()):
        if name not in keep:
            p.resetBasePositionAndOrientation(body, (3.0 + 0.3 * i, 3.0, 0.1), (0, 0, 0, 1),
                                              physicsClientId=scene.client)


def _at_goal(scene: Scene, obj: str, result: MotionResult) -> None:
    pos, _ = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
    gx, gy = SCENARIO.objects[obj].goal
    assert math.hypot(pos[0] - gx, pos[1] - gy) <= SCENARIO.world.goal_tolerance
    assert result.object_pose is not None
    assert abs(pos[2] - result.object_pose.position[2]) < 1e-6


@pytest.mark.timeout(60)
@pytest.mark.parametrize("obj", ALL)
def test_topdown_places_every_object(world: tuple[Scene, IKSolver], obj: str) -> None:
    scene, ik = world
    (result,) = run_to_end(scene, [_motion(scene, ik, "baxter", obj)])
    assert result.outcome == "placed", result.detail
    _at_goal(scene, obj, result)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("obj", PR2_OK)
def test_sideways_places_narrow_objects(world: tuple[Scene, IKSolver], obj: str) -> None:
    scene, ik = world
    _alone(scene, obj)
    (result,) = run_to_end(scene, [_motion(scene, ik, "pr2", obj)])
    assert result.outcome == "placed", result.detail
    _at_goal(scene, obj, result)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("obj", PR2_TOO_WIDE)
def test_sideways_cannot_place_wide_objects(world: tuple[Scene, IKSolver], obj: str) -> None:
    scene, ik = world
    _alone(scene, obj)
    (result,) = run_to_end(scene, [_motion(scene, ik, "pr2", obj)])
    assert result.outcome == "failed"
    assert "too wide" in result.detail


@pytest.mark.timeout(60)
def test_two_arms_move_at_once(world: tuple[Scene, IKSolver]) -> None:
    scene, ik = world
    _alone(scene, "burger", "orange")
    both = [_motion(scene, ik, "pr2", "burger"), _motion(scene, ik, "baxter", "orange")]
    results = run_to_end(scene, both)
    assert [r.outcome for r in results] == ["placed", "placed"], [r.detail for r in results]
    _at_goal(scene, "burger", results[0])
    _at_goal(scene, "orange", results[1])
    assert max(r.steps for r in results) < sum(r.steps for r in results)


@pytest.mark.timeout(30)
def test_an_arm_does_not_reach_through_another_object(world: tuple[Scene, IKSolver]) -> None:
    """In multi-robot-1 pr2's forearm would sweep through the cup on its way to the teapot: refused before moving;
    with the cup gone the same grasp is planned."""
    scene, ik = world
    (blocked,) = run_to_end(scene, [_motion(scene, ik, "pr2", "teapot")])
    assert blocked.outcome == "refused" and "another object" in blocked.detail and blocked.steps == 0, blocked
    _alone(scene, "teapot")
    (result,) = run_to_end(scene, [_motion(scene, ik, "pr2", "teapot")])
    assert result.outcome == "placed", result.detail


@pytest.mark.timeout(30)
def test_unreachable_grasp_fails_without_moving(world: tuple[Scene, IKSolver]) -> None:
    scene, ik = world
    far = Pose(position=(0.0, 2.0, 0.7), orientation=(1.0, 0.0, 0.0, 0.0))
    (result,) = run_to_end(scene, [pick_and_place(scene, ik, "baxter", "cup", far, (0.3, 0.14, 0.7))])
    assert result.outcome == "refused" and "IK unreachable" in result.detail
    assert result.steps == 0


def _stopped_after(scene: Scene, ik: IKSolver, robot: str, obj: str, steps: int) -> MotionResult:
    pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
    team, spec = SCENARIO.robot(robot), SCENARIO.objects[obj]
    arm = ArmMotion(scene, ik, robot, obj, nominal_grasp(pos, orn, spec, team.gripper, team.base, scene.table_top),
                    (*spec.goal, scene.table_top))
    run = arm.run()
    for _ in range(steps):
        next(run)
        p.stepSimulation(physicsClientId=scene.client)
    stopping = arm.stop()
    run.close()
    return run_to_end(scene, [stopping])[0]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("robot,obj", [("baxter", "cup"), ("baxter", "teapot"), ("pr2", "burger")])
def test_a_stopped_arm_puts_a_held_object_back_upright_and_can_start_again(
    world: tuple[Scene, IKSolver], robot: str, obj: str,
) -> None:
    """Stopped while reaching, lifting or carrying (a person wants the object): the object ends up standing on the
    table, never dropped from the lift, and a fresh pick-and-place from there succeeds; stopped while setting it
    down, it stands at its goal and the stop reports it placed."""
    scene, ik = world
    _alone(scene, obj)
    start = p.saveState(physicsClientId=scene.client)
    put_back = 0
    for steps in (200, 450, 600, 750):
        restore(scene, start)
        stopped = _stopped_after(scene, ik, robot, obj, steps)
        assert stopped.outcome in ("stopped", "placed"), stopped
        put_back += "put" in stopped.detail
        pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
        assert tilt_deg(orn) < 10, f"{obj} upright after a stop at step {steps}: {stopped.detail}"
        if stopped.outcome == "placed":  # stopped while setting it down: done after all
            assert at_goal(SCENARIO, obj, pos, orn), stopped
            continue
        again = run_to_end(scene, [_motion(scene, ik, robot, obj)])[0]
        assert again.outcome == "placed", (steps, again)
    assert put_back >= 1, "some stop came while the object was held"


@pytest.mark.timeout(60)
def test_an_object_moved_during_the_approach_is_not_closed_on(world: tuple[Scene, IKSolver]) -> None:
    """Pushed away after the arm planned its grasp (another arm, a person), the object is not closed on where
    it no longer stands: the arm reports it moved and backs off, leaving it standing for a fresh grasp."""
    scene, ik = world
    _alone(scene, "cup")
    body = scene.objects["cup"]
    motion = _motion(scene, ik, "baxter", "cup")
    next(motion)  # the grasp is planned where the cup stands
    (x, y, z), orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
    p.resetBasePositionAndOrientation(body, (x + 0.12, y, z), orn, physicsClientId=scene.client)
    (result,) = run_to_end(scene, [motion])
    assert result.outcome == "failed" and "moved" in result.detail, result.detail
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
    assert math.hypot(pos[0] - x - 0.12, pos[1] - y) < 0.01 and tilt_deg(orn) < 5.0
