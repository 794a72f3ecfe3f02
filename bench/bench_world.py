"""World-server cost figures: real-time factor at rest and with both arms moving, and pick-and-place wall time."""

from __future__ import annotations

import statistics
import time
from collections.abc import Generator

import pybullet as p

from grasping.nominal import nominal_grasp
from scenarios.schema import Scenario, load_scenario, resolve
from world.motion import IKSolver, MotionResult, pick_and_place, run_to_end
from world.scene import TIMESTEP, Scene, build_scene

REPEATS = 3


def _grasp_motion(
    scenario: Scenario, scene: Scene, ik: IKSolver, robot: str, obj: str
) -> Generator[None, None, MotionResult]:
    pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
    team = scenario.robot(robot)
    spec = scenario.objects[obj]
    grasp = nominal_grasp(pos, orn, spec, team.gripper, team.base, scene.table_top)
    return pick_and_place(scene, ik, robot, obj, grasp, (*spec.goal, scene.table_top))


def _fresh(scenario: Scenario) -> tuple[Scene, IKSolver]:
    client = p.connect(p.DIRECT)
    scene = build_scene(scenario, client)
    return scene, IKSolver(scene)


def _close(scene: Scene, ik: IKSolver) -> None:
    ik.close()
    p.disconnect(scene.client)


def rest_rtf(scenario: Scenario, steps: int = 2400) -> float:
    scene, ik = _fresh(scenario)
    t0 = time.perf_counter()
    for _ in range(steps):
        p.stepSimulation(physicsClientId=scene.client)
    wall = time.perf_counter() - t0
    _close(scene, ik)
    return steps * TIMESTEP / wall


def moving_rtf(scenario: Scenario) -> tuple[float, list[str]]:
    scene, ik = _fresh(scenario)
    motions = [
        _grasp_motion(scenario, scene, ik, "pr2", "burger"), _grasp_motion(scenario, scene, ik, "baxter", "orange"),
    ]
    t0 = time.perf_counter()
    results = run_to_end(scene, motions)
    wall = time.perf_counter() - t0
    _close(scene, ik)
    return max(r.steps for r in results) * TIMESTEP / wall, [r.outcome for r in results]


def one_pick(scenario: Scenario, robot: str, obj: str) -> tuple[float, float, str]:
    scene, ik = _fresh(scenario)
    motion = _grasp_motion(scenario, scene, ik, robot, obj)
    t0 = time.perf_counter()
    (result,) = run_to_end(scene, [motion])
    wall = time.perf_counter() - t0
    _close(scene, ik)
    return wall, result.steps * TIMESTEP, result.outcome


def main() -> None:
    scenario = load_scenario(resolve("multi-robot-1"))
    print(f"full scene at rest: real-time factor {statistics.median(rest_rtf(scenario) for _ in range(REPEATS)):.1f}")
    moving = [moving_rtf(scenario) for _ in range(REPEATS)]
    print(f"both arms moving: real-time factor {statistics.median(m[0] for m in moving):.1f} (outcomes {moving[0][1]})")
    for label, robot, obj in (("top-down", "baxter", "cup"), ("sideways", "pr2", "cup")):
        runs = [one_pick(scenario, robot, obj) for _ in range(REPEATS)]
        print(
            f"{label} pick-and-place ({robot}, {obj}): wall {statistics.median(r[0] for r in runs):.2f} s, "
            f"simulated {statistics.median(r[1] for r in runs):.1f} s, outcome {runs[0][2]}"
        )


if __name__ == "__main__":
    main()
