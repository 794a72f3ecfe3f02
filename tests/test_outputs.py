"""Run outputs from a recorded run: state spans for the timing diagram, the picture, grasp_scores.csv, the compare
table."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from agents.compare import attempts, describe, first_scores, table
from agents.invariants import working_intervals
from agents.recorder import Recorder
from agents.team import RunResult
from agents.timeline import draw, spans, time_range
from bus.messages import GraspScores, HumanTruth, NodeEvent, ObjectGrasp
from scenarios.schema import SHIPPED, load_scenario

pytestmark = pytest.mark.timeout(60)
SCENARIO = load_scenario(SHIPPED / "multi-robot-1.yaml")


def ev(agent: str, node: str, state: str, t: float) -> dict:
    return {"t": t, "sim_time": 10 * t, "agent": agent, "node": node, "state": state}


def test_spans_last_until_the_next_change() -> None:
    events = [ev("pr2", "PLACE-cup", "inactive", 0), ev("pr2", "PLACE-cup", "working", 1),
              ev("pr2", "PLACE-cup", "done", 3)]
    assert spans(events, "pr2", 50.0)["PLACE-cup"] == [(0, 10, "inactive"), (10, 20, "working"), (30, 20, "done")]


def test_the_diagram_starts_when_the_team_reports_in_not_at_the_launch() -> None:
    """The world's clock runs from the launch; a minute of start-up at --speed 10 must not fill the picture."""
    events = [{"t": 5.0, "sim_time": 50.0, "agent": "world", "detail": "up"}, ev("pr2", "PLACE-cup", "inactive", 58),
              ev("pr2", "PLACE-cup", "working", 60), ev("pr2", "PLACE-cup", "done", 78)]
    start, end = time_range(events)
    assert 570 < start < 580 and 780 < end < 800


def test_timeline_png_has_a_panel_per_teammate_and_run(tmp_path: Path) -> None:
    events = [ev("pr2", "PLACE-cup", "working", 1), ev("baxter", "PLACE-sandwich", "working", 1),
              ev("pr2", "PLACE-cup", "done", 2)]
    one = draw([("distance", events)], ["PLACE-cup", "PLACE-sandwich"], tmp_path / "one.png")
    two = draw([("distance", events), ("distance-and-grasp", events)], ["PLACE-cup", "PLACE-sandwich"],
               tmp_path / "two.png")
    import matplotlib.image as mpimg

    h1, w1 = mpimg.imread(one).shape[:2]
    h2, w2 = mpimg.imread(two).shape[:2]
    assert w1 == w2 and h2 > h1 > 0


def test_recorder_writes_scores_at_allocation(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, SCENARIO, started=0.0)
    rec.on_grasps(GraspScores(robot="pr2", seq=1, frame_seq=1, sim_time=0,
                              objects={"cup": ObjectGrasp(object="cup", score=87.4)}))
    rec.on_grasps(GraspScores(robot="baxter", seq=1, frame_seq=1, sim_time=0,
                              objects={"cup": ObjectGrasp(object="cup", score=55.0)}))
    rec.on_event(NodeEvent(agent="pr2", node="PLACE-cup", state="working", wall_time=1.0))
    rec.on_event(NodeEvent(agent="pr2", node="PLACE-cup", state="done", wall_time=2.0, by="pr2"))
    rec.close()
    rows = list(csv.DictReader((tmp_path / "grasp_scores.csv").open())) if rec.write_scores() else []
    assert rows == [{"t": "1.0", "object": "cup", "pr2": "87.4", "baxter": "55.0", "allocated_to": "pr2"}]
    assert rec.write_timeline("distance").stat().st_size > 0


def test_compare_describes_failed_then_recovered_attempts() -> None:
    events = [ev("pr2", "PLACE-sandwich", "working", 1), ev("pr2", "PLACE-sandwich", "inactive", 2),
              ev("baxter", "PLACE-sandwich", "working", 3), ev("baxter", "PLACE-sandwich", "done", 4)]
    assert describe(attempts(events)["PLACE-sandwich"]) == "pr2 FAILED -> baxter placed"


def test_compare_tells_a_refused_command_from_a_failed_attempt() -> None:
    """A command the world's planner refused (the arm never moved) reads ``refused``; one the arm tried and the
    physics failed reads ``FAILED``."""
    refused = {**ev("pr2", "PLACE-sandwich", "inactive", 2),
               "detail": "failed: refused arm would hit the table or another object at the grasp"}
    failed = {**ev("pr2", "PLACE-sandwich", "inactive", 4), "detail": "failed: failed too wide: 75 mm"}
    events = [ev("pr2", "PLACE-sandwich", "working", 1), refused, ev("pr2", "PLACE-sandwich", "working", 3), failed,
              ev("baxter", "PLACE-sandwich", "working", 5), ev("baxter", "PLACE-sandwich", "done", 6)]
    assert describe(attempts(events)["PLACE-sandwich"]) == "pr2 refused -> pr2 FAILED -> baxter placed"


@pytest.mark.parametrize("stop", ["conceded", "idle"])
def test_a_person_stopping_a_behavior_ends_their_working_span(tmp_path: Path, stop: str) -> None:
    """A person who leaves a behavior (conceded, or idle because its object moved away) no longer works on it;
    the span must not run on until the person's liveliness goes."""
    rec = Recorder(tmp_path, SCENARIO, started=0.0)
    for state, t in (("reaching", 1.0), (stop, 1.5), ("idle", 2.0)):
        rec.on_truth(HumanTruth(human="human", node="PLACE-cup" if t < 2 else None, object="cup" if t < 2 else None,
                                state=state, wall_time=t, sim_time=t))
    rec.close()
    assert [(iv.start, iv.end, iv.finished) for iv in working_intervals(rec.events)] == [(1.0, 1.5, False)]


def test_compare_shows_every_robots_score_when_a_behavior_was_first_allocated(tmp_path: Path) -> None:
    """The paper's argument is in the scores at allocation ("91 vs 13"): the table prints them beside who tried."""
    run = tmp_path / "distance-and-grasp"
    run.mkdir()
    (run / "grasp_scores.csv").write_text(
        "t,object,pr2,baxter,allocated_to\n1.0,sandwich,0.0,83.4,baxter\n5.0,sandwich,0.0,61.0,baxter\n")
    scores = first_scores(run)
    assert scores == {"sandwich": {"pr2": "0.0", "baxter": "83.4"}}
    events = [ev("baxter", "PLACE-sandwich", "working", 1), ev("baxter", "PLACE-sandwich", "done", 2)]
    summary = {"success": True, "ended": "complete", "makespan_sim_s": 20.0}
    text = table(SCENARIO, {"distance-and-grasp": (RunResult(0, summary, run), events)}, {"distance-and-grasp": scores})
    row = next(line for line in text.splitlines() if line.startswith("PLACE-sandwich"))
    assert "baxter placed  [pr2 0, baxter 83]" in row, text
