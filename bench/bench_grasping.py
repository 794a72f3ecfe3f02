"""Grasp-pipeline figures: scoring time per object against crop size, hand hypotheses evaluated per second, the
cost of the IK reachability filter, and how often the five best grasps are antipodal on the TRUE surface.

Runs single-threaded (BLAS pinned to one core) on ground-truth surface samples of the scenario's objects with
1 mm Gaussian noise, then on rendered head-camera frames through the grasp module's per-frame work, then per
object kind (the primitives, pybullet_data's mug and duck, random meshes) on single rendered views as the module
scores them: primitives completed by a half turn, meshes on what the camera saw. Prints medians and ratios;
asserts nothing. ``--kinds`` runs the last part alone.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from grasping.candidates import generate_candidates, local_axes, surface_cloud  # noqa: E402
from grasping.filters import Reachability  # noqa: E402
from grasping.hands import hand_for  # noqa: E402
from grasping.primitives import sample_object, true_normals  # noqa: E402
from grasping.quality import PadBand, grasp_quality, pad_quality  # noqa: E402
from grasping.score import ScoringParams, score_object  # noqa: E402
from scenarios.schema import GripperSpec, Scenario, load_scenario, resolve  # noqa: E402
from world.geometry import half_height  # noqa: E402
from world.ik import IKSolver  # noqa: E402

SIZES = (500, 2000, 8000, 32000)
REPEATS = 7
NOISE = 0.001
TOP = 5


def _crop(scenario: Scenario, name: str, n: int, rng: np.random.Generator, table: float) -> tuple[np.ndarray, tuple]:
    spec = scenario.objects[name]
    pos = (*spec.start, table + half_height(spec))
    pts, _ = sample_object(spec, n, rng, pos)
    return pts + rng.normal(0.0, NOISE, pts.shape), pos


def timing_vs_points(scenario: Scenario, table: float) -> None:
    gripper = GripperSpec(orientation="any", max_opening=0.08)
    params = ScoringParams()
    print("scoring time per object (no IK), median over objects x repeats:")
    print(f"  {'points':>7} {'total ms':>9} {'normals':>8} {'cands':>8} {'quality':>8} {'hands/s':>9}")
    base = None
    for n in SIZES:
        totals: list[float] = []
        hands: list[int] = []
        parts: dict[str, list[float]] = {"normals": [], "candidates": [], "quality": []}
        for name in scenario.objects:
            for rep in range(REPEATS):
                rng = np.random.default_rng(rep)
                pts, _ = _crop(scenario, name, n, rng, table)
                t0 = time.perf_counter()
                result = score_object(pts, None, table, gripper, None, rng, params=params)
                totals.append((time.perf_counter() - t0) * 1e3)
                hands.append(params.samples_for(min(n, params.max_points)) * params.num_approaches)
                for k in parts:
                    parts[k].append(result.timings_ms[k])
        med = statistics.median(totals)
        search_s = (statistics.median(parts["candidates"]) + statistics.median(parts["quality"])) / 1e3
        rate = statistics.median(hands) / search_s
        base = base or med
        print(
            f"  {n:>7} {med:>9.1f} {statistics.median(parts['normals']):>8.1f} "
            f"{statistics.median(parts['candidates']):>8.1f} {statistics.median(parts['quality']):>8.1f} "
            f"{rate:>9.0f}   x{med / base:.2f} of 500"
        )


def with_reachability(scenario: Scenario, table: float) -> None:
    ik = IKSolver(scenario)
    try:
        print("full pipeline with IK reachability (3,000-point crops, the other objects as obstacles):")
        for mate in scenario.teammates:
            reach = Reachability(ik, mate.name)
            rng = np.random.default_rng(0)
            crops = {name: _crop(scenario, name, 3000, rng, table)[0] for name in scenario.objects}
            times, filt, checks, scores = [], [], [], {}
            for name, pts in crops.items():
                others = np.concatenate([c for o, c in crops.items() if o != name])
                t0 = time.perf_counter()
                r = score_object(pts, others, table, mate.gripper, reach, np.random.default_rng(1))
                times.append((time.perf_counter() - t0) * 1e3)
                filt.append(r.timings_ms["filters"])
                checks.append(r.ik_checks)
                scores[name] = f"{r.score:.0f}/{r.raw_score:.0f}"
            print(
                f"  {mate.name:7s} ({mate.gripper.orientation}, {mate.gripper.max_opening * 100:.1f} cm): "
                f"median {statistics.median(times):.0f} ms/object, filters {statistics.median(filt):.0f} ms, "
                f"IK checks {statistics.median(checks):.0f}; score/raw "
                + ", ".join(f"{k} {v}" for k, v in scores.items())
            )
    finally:
        ik.close()


def antipodal_on_true_surface(scenario: Scenario, table: float) -> None:
    gripper = GripperSpec(orientation="any", max_opening=0.08)
    hand = hand_for(gripper)
    print(f"quality: fraction of each object's {TOP} best grasps antipodal against the TRUE surface")
    print("  (contacts re-found on a dense exact sample, analytic normals within the friction cone):")
    fractions = []
    for name, spec in scenario.objects.items():
        hits, total = 0, 0
        for rep in range(5):
            rng = np.random.default_rng(100 + rep)
            pts, pos = _crop(scenario, name, 3000, rng, table)
            cloud = surface_cloud(pts)
            cands = generate_candidates(cloud, hand, rng, table_z=table)
            scores = grasp_quality(cands, cloud, hand).scores
            best = np.argsort(-scores)[:TOP]
            best = best[scores[best] > 0]
            if not len(best):
                continue
            true_pts, _ = sample_object(spec, 20000, rng, pos)
            normals = true_normals(spec, true_pts, pos)
            top = cands.take(best)
            band = PadBand.of(local_axes(true_pts, top.centres, top.rotations), hand, 0.0)
            a, _, _ = pad_quality(band, normals, top.rotations, hand, 0.002)
            hits += int(np.sum(a > 0))
            total += len(best)
        frac = hits / total if total else float("nan")
        fractions.append(frac)
        print(f"  {name:9s} {frac:5.2f} ({hits}/{total})")
    print(f"  median {statistics.median(fractions):.2f}")


def rendered_frames(scenario: Scenario) -> None:
    import pybullet as p

    from grasping.module import Frame, GraspScorer
    from perception.cloud import SensorNoise
    from world.camera import render_head_camera
    from world.scene import build_scene

    client = p.connect(p.DIRECT)
    ik = IKSolver(scenario)
    try:
        scene = build_scene(scenario, client)
        print("grasp module on rendered head-camera frames (noisy depth, single view completed by symmetry):")
        for mate in scenario.teammates:
            scorer = GraspScorer(scenario, mate.name, Reachability(ik, mate.name))
            times: list[float] = []
            scores: dict[str, list[float]] = {name: [] for name in scenario.objects}
            for seq in range(1, REPEATS + 1):
                header, depth, seg = render_head_camera(scene, mate.name, seq, 0.0)
                depth = SensorNoise(seed=seq).apply(depth, header.far)
                t0 = time.perf_counter()
                msg = scorer.score_frame(Frame(header, depth, seg))
                times.append((time.perf_counter() - t0) * 1e3)
                for name, g in msg.objects.items():
                    scores[name].append(g.score)
            print(
                f"  {mate.name:7s} {header.width}x{header.height}: median {statistics.median(times):.0f} ms/frame "
                f"for {len(scores)} objects; score median [min-max] over {REPEATS} frames: "
                + ", ".join(f"{n} {statistics.median(s):.0f} [{min(s):.0f}-{max(s):.0f}]" for n, s in scores.items())
            )
    finally:
        ik.close()
        p.disconnect(client)


KIND_POSES = 5
RANDOM_MESHES = 20
JAWS = 0.08


def _kinds() -> dict[str, list[dict]]:
    """Each kind's objects as scenario entries: the paper's primitives, the mug (scaled to fit the jaws), the duck
    (stood up) and ``RANDOM_MESHES`` of pybullet_data's random meshes drawn (seed 0) from those whose narrowest
    horizontal extent fits the jaws."""
    from world.meshes import measure
    from world.meshes import resolve as resolve_mesh

    primitives = load_scenario(resolve("multi-robot-1")).objects
    kinds: dict[str, list[dict]] = {
        "primitives": [spec.model_dump(include={"shape", "size", "mass"}) for spec in primitives.values()],
        "mug": [{"shape": "mesh", "mesh": "objects/mug.urdf", "scale": 0.7, "mass": 0.2}],
        "duck": [{"shape": "mesh", "mesh": "duck_vhacd.urdf", "mesh_rpy": [90, 0, 0], "mass": 0.1}],
    }
    fitting = []
    for i in range(1000):
        name = f"random_urdfs/{i:03d}/{i:03d}.urdf"
        ext = measure(resolve_mesh(name)).extents
        if all(np.isfinite(ext)) and min(ext[0], ext[1]) < JAWS - 0.01:
            fitting.append(name)
    drawn = np.random.default_rng(0).choice(len(fitting), size=RANDOM_MESHES, replace=False)
    kinds["random meshes"] = [{"shape": "mesh", "mesh": fitting[i], "mass": 0.1} for i in sorted(drawn)]
    return kinds


def _alone(entry: dict) -> Scenario:
    """A table with ``entry`` alone on it and one panda (top-down or sideways grasps, 8 cm jaws) facing it."""
    from scenarios.schema import parse_scenario

    return parse_scenario({
        "name": "one-object", "objects": {"it": {**entry, "start": [0.0, 0.0], "goal": [0.2, 0.0]}},
        "teammates": [{"name": "arm", "base": [0.0, 0.55, -90.0], "gripper": {"orientation": "any",
                                                                              "max_opening": JAWS}}],
        "task": {"type": "PLACE", "object": "it"},
    })


def _antipodal_share(top_positions: np.ndarray, top_rotations: np.ndarray, truth: tuple[np.ndarray, np.ndarray],
                     hand: object) -> int:
    """How many of the grasps (world frame) are antipodal on the true surface (points, outward normals): contacts
    re-found on it, their normals within the friction cone of the jaws' push, the chord within the jaws."""
    from grasping.candidates import HandModel

    assert isinstance(hand, HandModel)
    points, normals = truth
    band = PadBand.of(local_axes(points, top_positions, top_rotations), hand, 0.0)
    a, _, _ = pad_quality(band, normals, top_rotations, hand, 0.002)
    return int(np.sum(a > 0))


def by_kind() -> None:
    import pybullet as p

    from grasping.candidates import complete_by_half_turn
    from grasping.module import table_height
    from grasping.sight import View, pixel_pitch
    from perception.cloud import SensorNoise, depth_to_points
    from perception.crops import ObjectCrops
    from perception.detect import detect_objects
    from world.camera import render_head_camera
    from world.geometry import from_frame, quat_to_matrix, transform, yaw_quaternion
    from world.meshes import sample_surface
    from world.scene import build_scene

    print(f"per object kind, {KIND_POSES} random poses each, one rendered view (1 mm depth noise), no IK: scoring time "
          f"per object and the share of the {TOP} best grasps antipodal on the TRUE surface; meshes scored on what the")
    print("  camera saw (not completed), and for comparison as if half-turn symmetric (completed):")
    gripper = GripperSpec(orientation="any", max_opening=JAWS)
    hand = hand_for(gripper)
    for kind, entries in _kinds().items():
        times: list[float] = []
        hits = {"seen": 0, "completed": 0}
        total = {"seen": 0, "completed": 0}
        scored = 0
        for entry in entries:
            scenario = _alone(entry)
            spec = scenario.objects["it"]
            client = p.connect(p.DIRECT)
            scene = build_scene(scenario, client, settle_steps=0)
            body = scene.objects["it"]
            rng = np.random.default_rng(7)
            for pose in range(KIND_POSES):
                x, y, yaw = rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.1), rng.uniform(0, 360)
                p.resetBasePositionAndOrientation(body, (x, y, scene.table_top + half_height(spec) + 0.001),
                                                  yaw_quaternion(yaw), physicsClientId=client)
                for _ in range(120):
                    p.stepSimulation(physicsClientId=client)
                at, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
                header, depth, seg = render_head_camera(scene, "arm", pose, 0.0)
                depth = SensorNoise(sigma0=0.001, seed=pose).apply(depth, header.far)
                points, index = depth_to_points(depth, header.view_matrix, header.proj_matrix, header.near, header.far)
                crops = ObjectCrops(seed=pose).update(points, index, seg, detect_objects(points, index, seg,
                                                                                         header.labels),
                                                      header.base.position, header.base.orientation)
                crop = crops.get("it")
                if crop is None:
                    continue
                geometry = spec.geometry
                if geometry is None:
                    truth = sample_object(spec, 20000, rng, at, orn)
                    truth = (truth[0], true_normals(spec, truth[0], at, orn))
                else:
                    local, normals = sample_surface(geometry.visual, 20000, rng)
                    truth = (from_frame(local, at, orn), normals @ quat_to_matrix(orn).T)
                for mode in ("seen", "completed") if geometry is not None else ("completed",):
                    t0 = time.perf_counter()
                    view = None
                    if mode == "seen":
                        camera = transform(np.asarray(header.camera.position)[None], crop.base_from_world)[0]
                        view = View.of(crop.points, camera, pixel_pitch(header.proj_matrix, header.height))
                        cloud = crop.points
                    else:
                        cloud = complete_by_half_turn(crop.points)
                    result = score_object(cloud, None, table_height(crop), gripper, None, np.random.default_rng(pose),
                                          base=header.base, keep=TOP, hand=hand, view=view)
                    if mode == ("seen" if geometry is not None else "completed"):
                        times.append((time.perf_counter() - t0) * 1e3)
                        scored += result.score > 0
                    if result.top is None or not len(result.top.scores):
                        continue
                    hits[mode] += _antipodal_share(result.top.positions, result.top.rotations, truth, hand)
                    total[mode] += len(result.top.scores)
            p.disconnect(client)
        shares = ", ".join(f"{mode} {hits[mode] / total[mode]:.0%} ({hits[mode]}/{total[mode]})"
                           for mode in ("seen", "completed") if total[mode])
        print(f"  {kind:14s} {len(entries):2d} objects: {statistics.median(times):5.1f} ms/object (median, "
              f"max {max(times):.0f}); a grasp in {scored}/{len(times)} views; top-{TOP} antipodal: {shares}")


def main() -> None:
    import sys

    if "--kinds" in sys.argv:
        by_kind()
        return
    scenario = load_scenario(resolve("multi-robot-1"))
    table = scenario.world.table_top + 0.001
    timing_vs_points(scenario, table)
    with_reachability(scenario, table)
    antipodal_on_true_surface(scenario, table)
    rendered_frames(scenario)
    by_kind()


if __name__ == "__main__":
    main()
