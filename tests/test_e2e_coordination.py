"""The paper's three ways a robot and a person meet over one behavior, each end to end with real processes.

One robot (baxter) and one scripted person share AND(PLACE-cup, PLACE-sugar) (tests/scenarios/). Each case sets
the person's script and pace so that the case arises: (a) they never want the same thing, (b) the person is
already at it when the robot looks, (c) the person turns to the robot's object while the robot moves, and answers
"I continue" or "take it". The robot learns what the person does only from the tracked hand.
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import pytest
import yaml

from agents.invariants import check, working_intervals
from scenarios.schema import load_scenario
from tests.conftest import processes_with

ROOT = Path(__file__).resolve().parent.parent
BASE = Path(__file__).resolve().parent / "scenarios" / "one-robot-one-person.yaml"
# How long (simulated seconds) a robot and the person may both work on one behavior: the question, the answer
# (at most 0.8 s here) and the arm's stop (putting a held object back, retreating, going home: up to about 5 s)
# before the robot's state changes.
DIALOG_SIM_S = 7.5
# A third object for the random-policy runs: on the person's right, where no other object lies in its direction.
BURGER = {"shape": "cylinder", "size": [0.06, 0.06, 0.045], "mass": 0.12, "start": [0.05, -0.2], "goal": [0.35, 0.08]}


def _scenario(tmp_path: Path, policy: dict[str, Any], objects: dict[str, dict[str, Any]] | None = None) -> Path:
    doc = yaml.safe_load(BASE.read_text())
    doc["humans"][0]["policy"].update(policy)
    for name, fields in (objects or {}).items():
        if name not in doc["objects"]:
            doc["task"]["children"].append({"type": "PLACE", "object": name})
        doc["objects"].setdefault(name, {}).update(fields)
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _run(tmp_path: Path, scenario: Path, seed: int = 1) -> tuple[list[dict], dict]:
    team = "case" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "cli", "run", "--no-record", str(scenario), "--speed", "3", "--seed",
                        str(seed),
                        "--out", str(out), "--team", team, "--timeout", "150"],
                       cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert "hrteam: " in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]
    assert processes_with(team) == []
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    summary = json.loads((out / "summary.json").read_text())
    violations = check(load_scenario(scenario).task, events, people={"person"}, person_overlap_s=DIALOG_SIM_S)
    assert violations == [], violations
    return events, summary


def _questions(events: list[dict]) -> list[dict]:
    return [e for e in events if e.get("kind") == "question"]


def _answers(events: list[dict]) -> list[dict]:
    return [e for e in events if e.get("kind") == "answer"]


def _robot_tried(events: list[dict], node: str) -> list:
    return [iv for iv in working_intervals(events) if iv.agent == "baxter" and iv.node == node]


def _placed_by_person(events: list[dict]) -> set[str]:
    return {e["node"] for e in events if e.get("truth") == "placed"}


@pytest.mark.timeout(240)
def test_case_a_no_overlap_robot_and_person_each_proceed(tmp_path: Path) -> None:
    """The person goes for the sugar, the robot for the cup: nobody asks anybody, each does their own. The sugar
    lies off to the person's side here, so no part of the reach to it heads for the cup (from the shared layout a
    slow machine's sparse hand samples once made the first guess the cup, and baxter asked)."""
    objects = {"sugar": {"start": [-0.20, -0.30]}}
    events, summary = _run(tmp_path, _scenario(tmp_path, {"script": [{"object": "sugar"}]}, objects))
    assert summary["success"], summary["ended"]
    assert _questions(events) == []
    assert _placed_by_person(events) == {"PLACE-sugar"}
    assert _robot_tried(events, "PLACE-sugar") == []
    assert [iv.finished for iv in _robot_tried(events, "PLACE-cup")] == [True]
    assert any(e.get("kind") == "intent" and e["object"] == "sugar" for e in events), (
        "the robot saw the person's intent"
    )


@pytest.mark.timeout(240)
def test_case_b_person_already_active_robot_concedes_at_once(tmp_path: Path) -> None:
    """The robot is busy with the sugar (its nearest) while the person slowly takes the cup; when the robot looks
    for its next behavior the person's cup is active in its model, so it leaves the cup without asking."""
    path = _scenario(
        tmp_path, {"script": [{"object": "cup"}], "reach_speed": 0.1},
        objects={"sugar": {"start": [0.0, 0.22]}, "cup": {"start": [0.32, -0.12]}},
    )
    events, summary = _run(tmp_path, path)
    assert summary["success"], summary["ended"]
    assert _questions(events) == []
    assert _placed_by_person(events) == {"PLACE-cup"}
    assert _robot_tried(events, "PLACE-cup") == [], "the robot never works on what the person does"
    sugar = _robot_tried(events, "PLACE-sugar")
    assert [iv.finished for iv in sugar] == [True]
    model_cup = [e for e in events if e["agent"] == "baxter/model:person" and e.get("node") == "PLACE-cup"
                 and e.get("state") == "working"]
    assert model_cup and model_cup[0]["t"] < sugar[0].end, "the person's cup was active when the robot chose again"


def _case_c(tmp_path: Path, answer: str) -> tuple[list[dict], dict]:
    path = _scenario(tmp_path, {"script": [{"object": "cup", "after_robot": True, "wait_s": 0.1, "answer": answer}],
                                "reach_speed": 0.6})
    events, summary = _run(tmp_path, path)
    questions = _questions(events)
    assert [(q["agent"], q["node"]) for q in questions] == [("baxter", "PLACE-cup")], questions
    answers = _answers(events)
    assert [(a["id"], a["decision"]) for a in answers] == [(questions[0]["id"], answer)], answers
    tried = _robot_tried(events, "PLACE-cup")
    assert tried and tried[0].start < questions[0]["t"], "the robot had started on the cup when the person came"
    return events, summary


@pytest.mark.timeout(240)
def test_case_c_yes_person_continues_robot_stops_and_moves_on(tmp_path: Path) -> None:
    events, summary = _case_c(tmp_path, "continue")
    assert summary["success"], summary["ended"]
    stopped = [e for e in events if e["agent"] == "baxter" and e.get("node") == "PLACE-cup"
               and "the person continues" in e.get("detail", "")]
    assert stopped, "the robot stopped its motion and released the cup"
    assert _placed_by_person(events) == {"PLACE-cup"}
    assert all(not iv.finished for iv in _robot_tried(events, "PLACE-cup"))
    assert [iv.finished for iv in _robot_tried(events, "PLACE-sugar")] == [True]
    assert summary["people"]["dialogs"]["continue"] == 1


@pytest.mark.timeout(240)
def test_case_c_no_person_concedes_robot_resumes(tmp_path: Path) -> None:
    events, summary = _case_c(tmp_path, "concede")
    assert summary["success"], summary["ended"]
    assert [iv.finished for iv in _robot_tried(events, "PLACE-cup")][-1:] == [True], "the robot took the cup"
    assert "PLACE-cup" not in _placed_by_person(events)
    assert any(e.get("truth") == "conceded" and e.get("node") == "PLACE-cup" for e in events)
    assert summary["people"]["dialogs"]["concede"] == 1


@pytest.mark.timeout(600)
@pytest.mark.parametrize("seed", [11, 12])
def test_random_person_policies_task_completes_and_overlap_stays_within_a_dialog(tmp_path: Path, seed: int) -> None:
    """Property over seeds: whatever the person prefers, however fast they react and move and whatever they
    answer, the task completes, each behavior once, and the robot never works on what the person works on for
    longer than a dialog takes (checked inside ``_run``)."""
    rng = random.Random(seed)
    objects = ["cup", "sugar", "burger"]
    policy = {
        # a script is deliberate (the person goes even for what the robot is seen doing): conflicts arise
        "script": [{"object": o, "wait_s": round(rng.uniform(0.0, 1.5), 2),
                    "answer": rng.choice(["continue", "concede"])}
                   for o in rng.sample(objects, rng.randint(1, 3))],
        "preferences": rng.sample(objects, 3),
        "reaction_s": round(rng.uniform(0.2, 1.5), 2),
        "reach_speed": round(rng.uniform(0.3, 0.9), 2),
        "answer": "random",
        "answer_delay_s": round(rng.uniform(0.1, 0.8), 2),
    }
    events, summary = _run(tmp_path, _scenario(tmp_path, policy, objects={"burger": BURGER}), seed=seed)
    assert summary["success"], (policy, summary["ended"])
    done = [e for e in events if e.get("state") == "done" and "kind" not in e and "/" not in e["agent"]
            and (e["agent"] == "person" or e.get("detail", "").startswith("placed"))]
    assert sorted(e["node"] for e in done) == ["PLACE-burger", "PLACE-cup", "PLACE-sugar"], (policy, done)


@pytest.mark.timeout(240)
def test_interactive_person_plays_from_the_terminal(tmp_path: Path) -> None:
    """`hrteam run SCENARIO --human person=interactive`: the person is played from stdin (choose an object by its
    number, answer questions y/n); the robot still learns what they do only from the simulated hand."""
    team = "play" + uuid.uuid4().hex[:8]
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "run", "--no-record", str(BASE), "--speed", "3", "--seed", "1", "--out", str(out),
         "--team", team, "--timeout", "150", "--human", "person=interactive"],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
    )
    try:
        lines, chose = _play(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(lines[-40:])
    assert chose, "".join(lines[-40:])
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert _placed_by_person(events) == {"PLACE-sugar"}, "".join(lines[-40:])
    assert any(e.get("kind") == "intent" and e["object"] == "sugar" for e in events)
    assert [iv.finished for iv in _robot_tried(events, "PLACE-cup")] == [True]
    assert processes_with(team) == []


def _play(proc: subprocess.Popen) -> tuple[list[str], bool]:
    """Play the person: choose the sugar when it is offered, answer every question "y"; returns the output."""
    assert proc.stdin is not None and proc.stdout is not None
    lines: list[str] = []
    options: dict[str, str] = {}
    chose = False
    for line in proc.stdout:
        lines.append(line)
        text = line.strip()
        if text.startswith(tuple(f"{i}. " for i in range(1, 10))):
            number, label = text.split(". ", 1)
            options[label.split(" ")[0]] = number
        elif "Do you continue with it?" in text:
            proc.stdin.write("y\n")
            proc.stdin.flush()
        elif text.startswith("hrteam: "):
            break
        if not chose and "sugar" in options:
            proc.stdin.write(options["sugar"] + "\n")
            proc.stdin.flush()
            chose = True
    proc.stdin.close()
    proc.wait(60)
    return lines, chose


@pytest.mark.timeout(240)
def test_unanswered_question_times_out_as_the_person_continuing(tmp_path: Path) -> None:
    """The person answers only after the scenario's dialog timeout: the robot takes the silence for "I continue",
    stops and moves on, and the record counts one timed-out dialog (the late answer does not count again)."""
    path = _scenario(tmp_path, {"script": [{"object": "cup", "after_robot": True, "wait_s": 0.1}],
                                "answer_delay_s": 4.0})
    doc = yaml.safe_load(path.read_text())
    doc["intent"] = {"dialog_timeout_s": 1.0}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    events, summary = _run(tmp_path, path)
    assert summary["success"], summary["ended"]
    assert summary["people"]["dialogs"]["asked"] == 1 and summary["people"]["dialogs"]["timed_out"] == 1, summary
    assert summary["people"]["dialogs"]["continue"] == 0
    assert any("the person continues" in e.get("detail", "") for e in events if e["agent"] == "baxter")
    assert _placed_by_person(events) == {"PLACE-cup"}
