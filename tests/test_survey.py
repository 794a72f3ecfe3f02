"""`hrteam scores`: each robot's grasp pipeline on its own rendered view, without a team, says who can grasp what
where, and why a zero is zero."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pybullet as p
import pytest

from grasping.survey import Survey, Verdict, format_scores, grid
from scenarios.schema import load_scenario, resolve

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = load_scenario(resolve("paper-2"))


@pytest.fixture(scope="module")
def survey() -> Iterator[Survey]:
    with Survey(SCENARIO) as s:
        yield s


@pytest.fixture(scope="module")
def start_scores(survey: Survey) -> dict[str, dict[str, Verdict]]:
    """What each robot scores with every object where paper-2 starts it (one scoring for the tests that read it)."""
    return survey.scores()


@pytest.mark.timeout(60)
def test_scores_say_who_can_grasp_what_and_why_not(start_scores: dict[str, dict[str, Verdict]]) -> None:
    """Where paper-2's objects start: the sideways pr2 finds no grasp of the sandwich (too wide for its jaws every
    way it can close), both robots perceive a good grasp of the cup, but baxter's planner reaches none."""
    pr2, baxter = start_scores["pr2"], start_scores["baxter"]
    assert pr2["sandwich"].score == 0 and pr2["sandwich"].why == "no grasp"
    assert pr2["cup"].score > 50
    cup = baxter["cup"]
    assert cup.score == 0 and cup.raw_score > 50 and cup.why == "unreachable"


@pytest.mark.timeout(90)
def test_a_score_map_follows_each_robots_reach(survey: Survey) -> None:
    """The cup near pr2's edge of the table is pr2's alone and near baxter's edge baxter's alone; a point where it
    would overlap another object is not scored, and the cup is back at its start afterwards."""
    xs, ys = [0.40, -0.20], [-0.20, 0.30]
    maps = survey.score_map("cup", xs, ys)
    assert maps["pr2"][0, 0] > 50 and maps["baxter"][0, 0] == 0
    assert maps["baxter"][1, 0] > 50 and maps["pr2"][1, 0] == 0
    assert not survey.free("cup", *SCENARIO.objects["sandwich"].start)
    assert survey.free("cup", 0.40, -0.20)
    moved = survey.score_map("cup", [SCENARIO.objects["sugar"].start[0]], [SCENARIO.objects["sugar"].start[1]])
    assert all(math.isnan(m[0, 0]) for m in moved.values())
    assert survey.scores()["pr2"]["cup"].score > 50


def test_grid_points_are_centred_and_cover_the_interval() -> None:
    assert grid(-0.5, 0.5, 0.25) == [-0.5, -0.25, 0.0, 0.25, 0.5]
    assert grid(0.0, 0.3, 0.2) == [0.05, 0.25]
    assert grid(0.0, 0.05, 0.2) == [0.025]


@pytest.mark.timeout(60)
def test_the_command_rejects_an_unknown_object_in_one_line() -> None:
    r = subprocess.run([sys.executable, "-m", "cli", "scores", "paper-2", "--object", "pizza"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--object 'pizza': not in paper-2" in r.stderr and "Traceback" not in r.stderr


def test_the_table_names_every_object_and_why_a_zero_is_zero(start_scores: dict[str, dict[str, Verdict]]) -> None:
    text = format_scores(SCENARIO, start_scores)
    rows = {line.split()[0]: line for line in text.splitlines() if line.split()}
    assert set(SCENARIO.objects) <= set(rows)
    assert "0 (0, no grasp)" in rows["sandwich"] and "unreachable" in rows["cup"]


@pytest.mark.timeout(60)
def test_an_object_at_its_goal_is_not_scored_by_a_grasp_module(survey: Survey) -> None:
    """Nobody sets out for an object standing at its goal, so a grasp module spends no scoring on it (score 0, no
    grasp); the survey, asking what a robot would score wherever an object stands, scores it there."""
    from grasping.filters import Reachability
    from grasping.module import Frame, GraspScorer
    from scenarios.goals import rest_height
    from world.camera import render_head_camera
    from world.geometry import yaw_quaternion

    spec, body = SCENARIO.objects["cup"], survey.scene.objects["cup"]
    surveyed = survey.score_map("cup", [spec.goal[0]], [spec.goal[1]])
    robot = max(surveyed, key=lambda r: surveyed[r][0, 0])
    assert surveyed[robot][0, 0] > 50, surveyed
    z = rest_height(SCENARIO, "cup")
    try:
        p.resetBasePositionAndOrientation(body, (*spec.goal, z), yaw_quaternion(spec.start_yaw),
                                          physicsClientId=survey.client)
        header, depth, seg = render_head_camera(survey.scene, robot, 1, 0.0)
        scorer = GraspScorer(SCENARIO, robot, Reachability(survey.ik, robot))
        scores = scorer.score_frame(Frame(header, depth, seg), survey._state()).objects
        assert scores["cup"].score == 0 and scores["cup"].grasp is None, scores["cup"]
        assert any(g.score > 50 for g in scores.values()), scores  # the others are scored as ever
    finally:
        p.resetBasePositionAndOrientation(body, (*spec.start, z), yaw_quaternion(spec.start_yaw),
                                          physicsClientId=survey.client)


def _parked_hand(obj: str) -> tuple[float, float, float]:
    """Where baxter's hand waits after putting ``obj`` down: its top-down grasp height at the goal, risen by
    the world's retreat (``world.motion``)."""
    from grasping.nominal import nominal_grasp
    from scenarios.goals import rest_height
    from world.motion import RETREAT

    spec = SCENARIO.objects[obj]
    baxter = next(t for t in SCENARIO.teammates if t.name == "baxter")
    at = (*spec.goal, rest_height(SCENARIO, obj))
    grasp = nominal_grasp(at, (0.0, 0.0, 0.0, 1.0), spec, baxter.gripper, baxter.base, SCENARIO.world.table_top)
    return grasp.position[0], grasp.position[1], grasp.position[2] + RETREAT


@pytest.mark.timeout(60)
def test_baxter_sees_the_burger_half_hidden_so_the_grasp_score_sends_it_to_pr2(
    survey: Survey, start_scores: dict[str, dict[str, Verdict]]
) -> None:
    """paper-2's story: pr2 sees the burger whole and grasps it well; baxter sees it half hidden behind the teapot
    and scores it low but not zero. From baxter's hand above the apple's goal (where it chooses the burger's
    allocation) the burger is nearer than the teapot, so by distance baxter takes the burger and with the grasp
    score the teapot, leaving the burger to pr2, which can take neither the teapot nor the sugar."""
    from agents.metric import activation_potential, distance_metric

    pr2, baxter = start_scores["pr2"], start_scores["baxter"]
    assert pr2["burger"].score > 85 and pr2["teapot"].score == 0 and pr2["sugar"].score == 0
    assert SCENARIO.metric.min_grasp_score <= baxter["burger"].score <= 60
    assert baxter["teapot"].score > 85 and baxter["sugar"].score > 85
    hand = _parked_hand("apple")
    where = survey.scene.object_poses()

    def potential(obj: str, mode: str) -> float:
        weights = SCENARIO.metric.model_copy(update={"mode": mode})
        return activation_potential(distance_metric(hand, where[obj][0]), baxter[obj].score, weights)

    for mode, first in (("distance", "burger"), ("distance-and-grasp", "teapot")):
        best = max(("burger", "teapot", "sugar"), key=lambda obj: potential(obj, mode))
        assert best == first, (mode, {obj: potential(obj, mode) for obj in ("burger", "teapot", "sugar")})


@pytest.mark.timeout(60)
def test_with_the_teapot_out_of_the_way_baxter_scores_the_burger_as_high_as_pr2() -> None:
    """The low score is the view, not the burger: with the teapot at its goal baxter sees the burger whole."""
    teapot = SCENARIO.objects["teapot"]
    objects = {**SCENARIO.objects, "teapot": teapot.model_copy(update={"start": teapot.goal})}
    with Survey(SCENARIO.model_copy(update={"objects": objects})) as moved:
        scores = moved.scores()
    assert scores["baxter"]["burger"].score > 85 and scores["pr2"]["burger"].score > 85
