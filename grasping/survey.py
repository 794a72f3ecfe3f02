"""What each robot's grasp module would score on a scenario's table, without starting a team: a design aid.

``Survey`` builds the scenario's scene in one pybullet client, renders each robot's head camera and runs that
robot's whole grasp pipeline (``GraspScorer``: crops, candidates, reachability by the arm's own planner with
the other objects in the way, orientation) on one frame. ``scores`` says what each robot scores where the
objects start; ``score_map`` where one object would score if it started at each point of a grid, so that a
scenario author can see where an object goes to which robot before running it (``hrteam scores``).

It is a tool, yet it lives in the library package on purpose: it is the grasp module's own pipeline run offline
(no bus, the module's ``GraspScorer`` and ``Reachability`` as they are), so it changes whenever they do and is
imported by ``cli.py``'s ``scores`` command and ``tests/test_survey.py``, which pins the scores the paper
scenarios' allocations rest on. Only the table formatting (``format_scores``, ``format_map``) is the tool's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from bus.messages import EffectorState, ObjectGrasp, Pose, WorldState
from grasping.filters import Reachability
from grasping.module import Frame, GraspScorer
from perception.cloud import SensorNoise
from scenarios.goals import rest_height
from scenarios.schema import Scenario
from world.camera import render_head_camera
from world.geometry import yaw_quaternion
from world.ik import IKSolver
from world.scene import Scene, build_scene

EDGE = 0.05  # m kept clear of the table's edges in a score map
GAP = 0.01  # m between two objects' footprints for a map point to count as free


@dataclass(frozen=True)
class Verdict:
    """One robot's filtered score of one object, its raw score, and why a zero is zero."""

    score: float
    raw_score: float
    why: str = ""

    @staticmethod
    def of(g: ObjectGrasp) -> Verdict:
        if g.score > 0:
            why = ""
        elif not g.liftable:
            why = "payload"
        elif g.candidates == 0 and g.raw_score <= 0:
            why = "no grasp"
        elif not g.reachable:
            why = "unreachable"
        elif not g.orientation_ok:
            why = "orientation"
        else:
            why = "low"
        return Verdict(float(g.score), float(g.raw_score), why)


def footprint(scenario: Scenario, name: str) -> float:
    """The radius of the circle an object covers on the table."""
    sx, sy, _ = scenario.objects[name].size
    return 0.5 * math.hypot(sx, sy) if scenario.objects[name].shape == "box" else 0.5 * sx


class Survey:
    """One scene and planner for a scenario; every score is a fresh grasp module's first frame of it."""

    def __init__(self, scenario: Scenario, seed: int = 0) -> None:
        self.scenario = scenario
        self.seed = seed
        self.client = p.connect(p.DIRECT)
        try:
            self.scene: Scene = build_scene(scenario, self.client)
            self.ik = IKSolver(scenario)
        except Exception:
            p.disconnect(self.client)
            raise
        self.seq = 0
        self.noise = {
            name: SensorNoise(n.sigma0, n.sigma2, n.dropout, seed + i)
            for i, (name, r) in enumerate(self.scene.robots.items())
            for n in [r.spec.camera.noise] if n.sigma0 > 0 or n.sigma2 > 0 or n.dropout > 0
        }

    def close(self) -> None:
        self.ik.close()
        p.disconnect(self.client)

    def __enter__(self) -> Survey:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def robots(self) -> list[str]:
        return list(self.scene.robots)

    def table_extent(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x min, x max) and (y min, y max) of the table top, less ``EDGE``."""
        lo, hi = p.getAABB(self.scene.table, -1, physicsClientId=self.client)
        for link in range(p.getNumJoints(self.scene.table, physicsClientId=self.client)):
            a, b = p.getAABB(self.scene.table, link, physicsClientId=self.client)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        return (float(lo[0]) + EDGE, float(hi[0]) - EDGE), (float(lo[1]) + EDGE, float(hi[1]) - EDGE)

    def _state(self) -> WorldState:
        objects = {name: Pose(position=pos, orientation=orn) for name, (pos, orn) in self.scene.object_poses().items()}
        effectors = {}
        for name in self.scene.robots:
            pos, orn = self.scene.grasp_frame(name)
            effectors[name] = EffectorState(pose=Pose(position=pos, orientation=orn), busy=False)
        return WorldState(seq=self.seq, sim_time=0.0, objects=objects, effectors=effectors)

    def _score(self, robot: str, only: Sequence[str] | None = None) -> dict[str, Verdict]:
        self.seq += 1
        # wherever the object stands, its goal included: the question is what the robot would score there
        scorer = GraspScorer(self.scenario, robot, Reachability(self.ik, robot), seed=self.seed, skip_placed=False)
        header, depth, seg = render_head_camera(self.scene, robot, self.seq, 0.0)
        if robot in self.noise:
            depth = self.noise[robot].apply(depth, header.far)
        frame = Frame(header, depth, seg)
        scores = scorer.score_frame(frame, self._state(), only=only)
        return {name: Verdict.of(g) for name, g in scores.objects.items()}

    def scores(self) -> dict[str, dict[str, Verdict]]:
        """Robot -> object -> verdict, with every object where the scenario starts it."""
        return {robot: self._score(robot) for robot in self.robots}

    def free(self, name: str, x: float, y: float) -> bool:
        """Whether ``name`` standing at (x, y) keeps clear of every other object where it starts."""
        r = footprint(self.scenario, name)
        return all(
            math.dist((x, y), self.scenario.objects[other].start) >= r + footprint(self.scenario, other) + GAP
            for other in self.scenario.objects if other != name
        )

    def score_map(self, name: str, xs: Sequence[float], ys: Sequence[float]) -> dict[str, np.ndarray]:
        """Robot -> len(ys) x len(xs) filtered scores of ``name`` standing upright at each (x, y), the other
        objects where they start; NaN where it would overlap one of them."""
        spec = self.scenario.objects[name]
        body = self.scene.objects[name]
        z = rest_height(self.scenario, name)
        out = {robot: np.full((len(ys), len(xs)), np.nan) for robot in self.robots}
        try:
            for i, y in enumerate(ys):
                for j, x in enumerate(xs):
                    if not self.free(name, x, y):
                        continue
                    p.resetBasePositionAndOrientation(body, (x, y, z), yaw_quaternion(spec.start_yaw),
                                                      physicsClientId=self.client)
                    for robot in self.robots:
                        out[robot][i, j] = self._score(robot, only=[name])[name].score
        finally:
            x0, y0 = spec.start
            p.resetBasePositionAndOrientation(body, (x0, y0, z), yaw_quaternion(spec.start_yaw),
                                              physicsClientId=self.client)
        return out


def grid(lo: float, hi: float, step: float) -> list[float]:
    """Points from ``lo`` to ``hi`` every ``step``, centred in the interval."""
    n = max(1, int(math.floor((hi - lo) / step + 1e-9)) + 1)
    start = 0.5 * (lo + hi) - 0.5 * step * (n - 1)
    return [round(start + k * step, 4) for k in range(n)]


def _cell(score: float) -> str:
    if math.isnan(score):
        return "##"
    return "." if score <= 0 else f"{score:.0f}"


def _robot_label(scenario: Scenario, robot: str) -> str:
    t = scenario.robot(robot)
    return f"{robot} ({t.model}, {t.gripper.orientation}, base at {t.base[0]:+.2f}, {t.base[1]:+.2f})"


def format_scores(scenario: Scenario, scores: dict[str, dict[str, Verdict]]) -> str:
    """A table, object by robot: the filtered score, and the raw score with the reason where it is zeroed."""
    robots = list(scores)
    rows = [["object", *(_robot_label(scenario, r) for r in robots)]]
    for name in scenario.objects:
        row = [name]
        for r in robots:
            v = scores[r][name]
            row.append(f"{v.score:.0f}" if v.score > 0 else f"0 ({v.raw_score:.0f}, {v.why})")
        rows.append(row)
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(f"(filtered score, else 0 (raw score, why); with distance-and-grasp a robot counts a score only "
                 f"from min_grasp_score = {scenario.metric.min_grasp_score:g})")
    return "\n".join(lines)


def format_map(scenario: Scenario, name: str, xs: Sequence[float], ys: Sequence[float],
               maps: dict[str, np.ndarray]) -> str:
    """One grid per robot, +y up: the filtered score of ``name`` if it started there ("." for 0, "##" where it
    would overlap another object)."""
    lines = [f"{name}: each robot's filtered score if it started at (x, y); the other objects where they start"]
    for robot, m in maps.items():
        lines += ["", _robot_label(scenario, robot), "  y \\ x " + "".join(f"{x:>6.2f}" for x in xs)]
        for i in reversed(range(len(ys))):
            lines.append(f"{ys[i]:>7.2f} " + "".join(f"{_cell(float(v)):>6}" for v in m[i]))
    return "\n".join(lines)
