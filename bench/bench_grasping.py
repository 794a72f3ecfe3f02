"""Grasp-pipeline figures: scoring time per object against crop size, hand hypotheses evaluated per second, the
cost of the IK reachability filter, and how often the five best grasps are antipodal on the TRUE surface.

Runs single-threaded (BLAS pinned to one core) on ground-truth surface samples of the scenario's objects with
1 mm Gaussian noise, then on rendered head-camera frames through the grasp module's per-frame work. Prints
medians and ratios; asserts nothing.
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


def main() -> None:
    scenario = load_scenario(resolve("multi-robot-1"))
    table = scenario.world.table_top + 0.001
    timing_vs_points(scenario, table)
    with_reachability(scenario, table)
    antipodal_on_true_surface(scenario, table)
    rendered_frames(scenario)


if __name__ == "__main__":
    main()
