"""Execution against the filtered score: over random object poses, does a grasp the grasp module lets through
succeed when the arm executes it, and does a refused one really fail? Also the camera-to-score time per frame.

Per trial: one object at a random position and yaw on the table (the other objects parked away), each robot's
head-camera frame rendered and scored by that robot's grasp module pipeline (``GraspScorer``, IK filters
included), then the published grasp executed in the physics (``ArmMotion``) from the arm's home pose. Prints
success rates by verdict and robot, and the scoring time median; asserts nothing.

    .venv/bin/python bench/bench_execution.py [TRIALS] [--scenario S] [--objects a,b]   (default 50 per robot and
        object, multi-robot-1's two pandas; bench/scenarios/arm-models.yaml has one arm of each model, and
        tests/scenarios/mesh-objects.yaml the mug, the duck and a random mesh: --objects mug,duck,blob)
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

from bus.messages import EffectorState, Pose, WorldState  # noqa: E402
from grasping.filters import Reachability  # noqa: E402
from grasping.module import Frame, GraspScorer  # noqa: E402
from grasping.nominal import box_orientation, nominal_grasp, snap_to_gripper  # noqa: E402
from perception.cloud import SensorNoise  # noqa: E402
from scenarios.schema import load_scenario, resolve  # noqa: E402
from world.camera import render_head_camera  # noqa: E402
from world.geometry import half_height  # noqa: E402
from world.ik import IKSolver  # noqa: E402
from world.motion import ArmMotion, run_to_end  # noqa: E402
from world.scene import build_scene, reset_arm, restore  # noqa: E402

OBJECTS = ("cup", "teapot", "burger", "sandwich", "apple")  # the default: multi-robot-1's and arm-models' objects
X, Y = (-0.40, 0.40), (-0.25, 0.25)


def _state(scene) -> WorldState:
    cid = scene.client
    objects = {n: Pose(position=pos, orientation=orn) for n, b in scene.objects.items()
               for pos, orn in [p.getBasePositionAndOrientation(b, physicsClientId=cid)]}
    effectors = {
        n: EffectorState(pose=Pose(position=(0, 0, 1), orientation=(0, 0, 0, 1)), busy=False) for n in scene.robots
    }
    return WorldState(seq=1, sim_time=0.0, objects=objects, effectors=effectors)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trials", type=int, nargs="?", default=50)
    ap.add_argument("--scenario", default="multi-robot-1")
    ap.add_argument("--objects", default=",".join(OBJECTS), help="comma-separated objects of the scenario to try")
    args = ap.parse_args()
    objects = tuple(args.objects.split(","))
    trials = args.trials
    scenario = load_scenario(resolve(args.scenario))
    client = p.connect(p.DIRECT)
    scene = build_scene(scenario, client)
    world_ik, module_ik = IKSolver(scene), IKSolver(scenario)
    rng = np.random.default_rng(7)
    parked = {n: (3.0 + 0.3 * i, 3.0, 0.1) for i, n in enumerate(scene.objects)}
    outcomes: dict[tuple[str, str], Counter] = {}
    frame_ms: list[float] = []
    scorers = {
        t.name: GraspScorer(scenario, t.name, Reachability(module_ik, t.name), seed=1) for t in scenario.teammates
    }
    t_start = time.perf_counter()
    for obj in objects:
        spec = scenario.objects[obj]
        half = half_height(spec)
        for trial in range(trials):
            x, y, yaw = rng.uniform(*X), rng.uniform(*Y), rng.uniform(-math.pi, math.pi)
            for robot in scorers:
                saved = p.saveState(physicsClientId=client)
                for name, body in scene.objects.items():
                    where = (x, y, scene.table_top + half + 0.002) if name == obj else parked[name]
                    p.resetBasePositionAndOrientation(
                        body, where, p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client
                    )
                for r in scene.robots.values():
                    reset_arm(client, r)
                for _ in range(60):
                    p.stepSimulation(physicsClientId=client)
                header, depth, seg = render_head_camera(scene, robot, trial + 1, 0.0)
                depth = SensorNoise(seed=trial).apply(depth, header.far)
                scorer = scorers[robot]
                scorer.history.clear()
                t0 = time.perf_counter()
                scores = scorer.score_frame(Frame(header, depth, seg), _state(scene))
                frame_ms.append((time.perf_counter() - t0) * 1e3)
                g = scores.objects[obj]
                verdict = "scored" if g.score >= scenario.metric.min_grasp_score else "refused"
                pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=client)
                team = scenario.robot(robot)
                grasp = g.grasp if g.grasp is not None else nominal_grasp(
                    pos, orn, spec, team.gripper, team.base, scene.table_top
                )
                grasp = snap_to_gripper(grasp, team.gripper, team.base, scenario.world.table_top,
                                        box_orientation(spec, orn))
                motion = ArmMotion(scene, world_ik, robot, obj, grasp, (*spec.goal, scene.table_top))
                (result,) = run_to_end(scene, [motion.run()])
                reason = result.detail.split(";")[0].split("(")[0].strip()
                why = result.outcome if result.outcome == "placed" else reason
                outcomes.setdefault((robot, verdict), Counter())[why] += 1
                restore(scene, saved)
                p.removeState(saved, physicsClientId=client)
    world_ik.close()
    module_ik.close()
    p.disconnect(client)
    print(f"execution vs filtered score: {trials} random poses x {len(objects)} objects ({', '.join(objects)}) "
          f"per robot, {scenario.name} goals, {time.perf_counter() - t_start:.0f} s")
    for (robot, verdict), c in sorted(outcomes.items()):
        n = sum(c.values())
        model = scenario.robot(robot).model
        print(f"  {robot:8s} {model:6s} {verdict:8s} {n:4d} trials: placed {c['placed'] / n:5.1%}  "
              + "; ".join(f"{k}: {v}" for k, v in c.most_common() if k != "placed"))
    print(f"  camera frame to scores (one object on the table, IK filters, single thread): median "
          f"{statistics.median(frame_ms):.0f} ms, p90 {sorted(frame_ms)[int(0.9 * (len(frame_ms) - 1))]:.0f} ms")


if __name__ == "__main__":
    main()
