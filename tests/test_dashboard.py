"""The dashboard's state from the run's messages (pure), what a web-played person is offered, and the web side's
HTTP surface on a real uvicorn server: the page, the state, the event feed and the clicks it turns into
PersonInput messages."""

from __future__ import annotations

import asyncio
import json
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from agents.dashboard import Dashboard, load_run
from agents.dashboard_web import Web, serve
from agents.recorder import Recorder
from agents.timeline import spans
from agents.tree import TaskTree
from agents.web_person import options
from bus.messages import (
    DialogAnswer,
    EffectorState,
    NodeEvent,
    NodeReport,
    OpenQuestion,
    PeerStatus,
    PersonInput,
    PersonPrompt,
    Pose,
    Question,
    WorldState,
)
from scenarios.schema import Scenario

pytestmark = pytest.mark.timeout(30)


def _scenario() -> Scenario:
    return Scenario.model_validate({
        "name": "dash",
        "objects": {
            "cup": {"shape": "cylinder", "size": [0.06, 0.06, 0.09], "mass": 0.2, "start": [0.1, 0.2],
                    "goal": [0.3, 0.1]},
            "box": {"shape": "box", "size": [0.1, 0.05, 0.05], "mass": 0.2, "start": [-0.1, 0.2], "goal": [-0.3, 0.1]},
            "apple": {"shape": "sphere", "size": [0.07, 0.07, 0.07], "mass": 0.1, "start": [0.0, -0.2],
                      "goal": [0.1, -0.3]},
            "orange": {"shape": "sphere", "size": [0.07, 0.07, 0.07], "mass": 0.1, "start": [0.2, -0.2],
                       "goal": [0.2, -0.3]},
        },
        "teammates": [{"name": "pr2", "base": [0.0, -0.6, 90.0], "gripper": {"orientation": "sideways"}},
                      {"name": "baxter", "base": [0.0, 0.6, -90.0], "gripper": {"orientation": "top-down"}}],
        "humans": [{"name": "human", "base": [0.85, 0.0, 180.0]}],
        "task": {"type": "THEN", "name": "all", "children": [
            {"type": "AND", "name": "first", "children": [{"type": "PLACE", "object": "cup"},
                                                          {"type": "PLACE", "object": "box"}]},
            {"type": "OR", "name": "fruit", "children": [{"type": "PLACE", "object": "apple"},
                                                         {"type": "PLACE", "object": "orange"}]},
        ]},
    })


def _ev(rec: Recorder, agent: str, node: str, state: str, sim: float, detail: str = "", by: str | None = None) -> None:
    rec.on_event(NodeEvent(agent=agent, node=node, state=state, wall_time=time.time(), sim_time=sim, detail=detail,
                           by=by))


def _record(tmp_path: Path) -> tuple[Recorder, Dashboard]:
    """A real recorder with a live dashboard listening, fed a short run: pr2 wins the cup, baxter loses it and
    takes the box, fails once, places it; a question to the person, answered; pr2's model of the person."""
    sc = _scenario()
    rec = Recorder(tmp_path, sc)
    dash = Dashboard(sc, speed=2.0, web_people=("human",))
    rec.listeners.append(dash.on_row)
    _ev(rec, "pr2", "PLACE-cup", "working", 1.0, "claim won")
    _ev(rec, "baxter", "PLACE-cup", "inactive", 1.1, "claim-lost to pr2")
    _ev(rec, "baxter", "PLACE-box", "working", 1.5, "claim won")
    _ev(rec, "baxter", "PLACE-box", "inactive", 4.0, "failed: refused IK unreachable")
    _ev(rec, "pr2/model:human", "PLACE-apple", "active", 4.2)
    rec.on_question(Question(id="pr2-q1", robot="pr2", human="human", node="PLACE-cup", object="cup",
                             wall_time=time.time()))
    rec.on_answer(DialogAnswer(id="pr2-q1", human="human", robot="pr2", node="PLACE-cup", decision="concede",
                               wall_time=time.time()))
    rec.on_answer(DialogAnswer(id="pr2-q1", human="human", robot="pr2", node="PLACE-cup", decision="continue",
                               wall_time=time.time(), timed_out=True))  # late: the first answer stands
    _ev(rec, "pr2", "PLACE-cup", "done", 5.0, "placed", by="pr2")
    _ev(rec, "baxter", "PLACE-box", "working", 5.5, "claim won")
    return rec, dash


def _node(tree: dict, name: str) -> dict:
    stack = [tree]
    while stack:
        n = stack.pop()
        if n["name"] == name:
            return n
        stack += n.get("children", [])
    raise KeyError(name)


def test_trees_follow_the_recorders_rows_and_goals_take_their_childrens_state(tmp_path: Path) -> None:
    rec, dash = _record(tmp_path)
    snap = dash.snapshot()
    assert list(snap["trees"]) == ["pr2", "baxter", "human", "pr2/model:human"]
    pr2, baxter = snap["trees"]["pr2"], snap["trees"]["baxter"]
    assert _node(pr2, "PLACE-cup")["state"] == "done" and _node(pr2, "first")["state"] == "inactive"
    assert _node(baxter, "PLACE-box")["state"] == "working" and _node(baxter, "first")["state"] == "working"
    assert _node(baxter, "all")["state"] == "working" and _node(baxter, "fruit")["state"] == "inactive"
    assert _node(snap["trees"]["pr2/model:human"], "fruit")["state"] == "active"
    assert snap["working"] == {"baxter": "PLACE-box"}
    assert snap["done"] == 1 and snap["total"] == 3  # cup, box and one fruit
    # baxter places the box, someone one fruit: every goal done by its own rule (OR: one alternative)
    _ev(rec, "baxter", "PLACE-box", "done", 7.0, "placed", by="baxter")
    _ev(rec, "baxter", "PLACE-cup", "done", 7.0, by="pr2")
    _ev(rec, "baxter", "PLACE-orange", "done", 9.0, by="baxter")
    tree = dash.snapshot()["trees"]["baxter"]
    assert [_node(tree, n)["state"] for n in ("first", "fruit", "all", "PLACE-apple")] == \
        ["done", "done", "done", "inactive"]


def test_claims_lost_failures_and_dialogs_are_listed_with_their_causes(tmp_path: Path) -> None:
    _, dash = _record(tmp_path)
    snap = dash.snapshot()
    assert [(c["agent"], c["node"], c["detail"]) for c in snap["claims_lost"]] == \
        [("baxter", "PLACE-cup", "claim-lost to pr2")]
    assert [(f["agent"], f["node"], f["detail"], f["sim_time"]) for f in snap["failures"]] == \
        [("baxter", "PLACE-box", "failed: refused IK unreachable", 4.0)]
    [d] = snap["dialogs"]
    assert (d["robot"], d["human"], d["node"], d["decision"], d["timed_out"]) == \
        ("pr2", "human", "PLACE-cup", "concede", False)


def test_the_timeline_is_timeline_pngs_rows(tmp_path: Path) -> None:
    rec, dash = _record(tmp_path)
    tl = dash.snapshot()["timeline"]
    assert tl["from"] < 1.0 and tl["to"] > 5.5
    for agent in ("pr2", "baxter"):
        want = {n: [(round(s, 3), round(d, 3), st) for s, d, st in r]
                for n, r in spans(rec.events, agent, tl["to"]).items()}
        assert tl["agents"][agent] == want
    assert [st for _, _, st in tl["agents"]["baxter"]["PLACE-box"]] == ["working", "inactive", "working"]


def test_potentials_come_from_robots_statuses_and_only_changes_count(tmp_path: Path) -> None:
    _, dash = _record(tmp_path)
    status = PeerStatus(agent="pr2", clock=3, full=True, nodes=[
        NodeReport(node="PLACE-box", state="active", activation_level=0.5, activation_potential=3.25)])
    before = dash.version
    dash.on_status(status)
    assert dash.version == before + 1
    dash.on_status(status.model_copy(update={"clock": 4}))
    assert dash.version == before + 1, "the same figures again are no news"
    dash.on_status(PeerStatus(agent="human", clock=9, full=True, nodes=[
        NodeReport(node="PLACE-box", state="active", activation_potential=9.0)]))
    box = _node(dash.snapshot()["trees"]["pr2"], "PLACE-box")
    assert (box["level"], box["potential"]) == (0.5, 3.25)
    assert _node(dash.snapshot()["trees"]["baxter"], "PLACE-box")["potential"] is None


def test_a_web_persons_prompt_counts_the_robots_wait_down_in_world_time() -> None:
    wall = [100.0]
    dash = Dashboard(_scenario(), speed=2.0, web_people=("human",), clock=lambda: wall[0])
    q = OpenQuestion(id="pr2-q1", robot="pr2", node="PLACE-cup", object="cup", asked_sim=10.0, timeout_s=8.0)
    dash.on_prompt(PersonPrompt(human="human", seq=5, wall_time=time.time(), sim_time=10.0, question=q))
    dash.on_prompt(PersonPrompt(human="human", seq=4, wall_time=time.time() - 5, choosing=True,
                                choices=["PLACE-box"]))  # an older prompt, late
    dash.on_prompt(PersonPrompt(human="ghost", seq=9, wall_time=time.time(), choosing=True, choices=["PLACE-box"]))
    dash.on_world(WorldState(seq=1, sim_time=13.0, objects={}, effectors={}))
    p = dash.snapshot()["prompts"]["human"]
    assert p["question"]["id"] == "pr2-q1" and p["choices"] == []
    assert p["question"]["left_sim_s"] == 5.0 and p["question"]["left_wall_s"] == 2.5
    assert "ghost" not in dash.snapshot()["prompts"]
    wall[0] += 2.0  # the world runs at 0.5x, not the 2x asked (waiting for grasp scores, say)
    dash.on_world(WorldState(seq=2, sim_time=14.0, objects={}, effectors={}))
    q = dash.snapshot()["prompts"]["human"]["question"]
    assert q["left_sim_s"] == 4.0 and q["left_wall_s"] == 8.0
    dash.on_world(WorldState(seq=3, sim_time=30.0, objects={}, effectors={}))
    assert dash.snapshot()["prompts"]["human"]["question"]["left_sim_s"] == 0.0


def test_the_top_view_shows_objects_where_the_world_has_them() -> None:
    dash = Dashboard(_scenario())
    table = dash.table()
    assert table["objects"]["cup"]["x"] == 0.1 and table["sim_time"] is None  # where it starts, before any state
    assert table["table"]["half"] == [0.751, 0.501]
    dash.on_world(WorldState(
        seq=1, sim_time=2.0,
        objects={"cup": Pose(position=(0.25, 0.12, 0.67), orientation=(0, 0, 0.7071068, 0.7071068))},
        effectors={"pr2": EffectorState(pose=Pose(position=(0.2, 0.1, 0.8)), busy=True, working_on="cup")},
        hands={"human": Pose(position=(0.6, 0.0, 0.75))}))
    table = dash.table()
    cup = table["objects"]["cup"]
    assert (cup["x"], cup["y"], cup["goal"]) == (0.25, 0.12, (0.3, 0.1)) and abs(cup["yaw"] - 1.571) < 1e-3
    assert table["effectors"]["pr2"]["working_on"] == "cup" and table["hands"]["human"]["x"] == 0.6
    assert table["objects"]["box"]["x"] == -0.1 and set(table["bases"]) == {"pr2", "baxter", "human"}


def test_a_finished_run_from_its_files_shows_what_the_live_dashboard_did(tmp_path: Path) -> None:
    rec, live = _record(tmp_path)
    rec.close()
    rec.summary(_scenario(), ended="complete", wall_s=3.0, extra={"speed": 2.0})
    done = load_run(tmp_path, _scenario())
    a, b = live.snapshot(), done.snapshot()
    for key in ("trees", "claims_lost", "failures", "dialogs", "done", "working"):
        assert a[key] == b[key], key
    assert b["live"] is False and b["ended"] == "complete" and b["summary"]["speed"] == 2.0


def test_a_web_person_is_offered_what_the_task_allows_and_what_a_robot_is_on() -> None:
    tree = TaskTree.from_spec(_scenario().task)
    robots = {"pr2", "baxter"}
    assert options(tree, {}, robots) == (["PLACE-cup", "PLACE-box"], {})  # THEN: the fruit waits
    tree.set_working("PLACE-cup", "pr2")
    tree.set_working("PLACE-box", "someone-else")
    assert options(tree, {}, robots) == (["PLACE-cup"], {"PLACE-cup": "pr2"})
    assert options(tree, {"PLACE-cup": 1.0}, robots) == ([], {})  # recently left
    tree.set_done("PLACE-cup", "pr2")
    tree.set_done("PLACE-box", "someone-else")
    tree.set_working("PLACE-apple", "baxter")
    assert options(tree, {}, robots) == (["PLACE-apple"], {"PLACE-apple": "baxter"}), "the OR's other branch is out"


def _post(url: str, body: bytes) -> tuple[int, dict]:
    req = urllib.request.Request(url, data=body, headers={"content-type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def _get(url: str) -> tuple[str, bytes]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.headers["content-type"], r.read()


def _first_event(url: str) -> list[str]:
    with urllib.request.urlopen(url, timeout=5) as r:
        lines: list[str] = []
        while len([x for x in lines if x.startswith("data: ")]) < 2:
            lines.append(r.readline().decode().rstrip("\n"))
        return lines


async def test_the_web_side_serves_the_page_the_feed_and_turns_clicks_into_person_inputs() -> None:
    sent: list[PersonInput] = []
    dash = Dashboard(_scenario(), web_people=("human",))
    served = await serve(Web(dash, sent.append))
    finished = await serve(Web(Dashboard(_scenario(), live=False)))
    try:
        url = served.url
        kind, html = await asyncio.to_thread(_get, url)
        assert kind.startswith("text/html") and b"new EventSource(\"/events\")" in html
        _, state = await asyncio.to_thread(_get, url + "api/state")
        assert json.loads(state)["scenario"] == "dash"
        feed = await asyncio.to_thread(_first_event, url + "events")
        assert "event: table" in feed and "event: state" in feed
        click = url + "api/person/human"
        assert await asyncio.to_thread(_post, click, b'{"node": "PLACE-cup"}') == (200, {"ok": True})
        assert await asyncio.to_thread(_post, click, b'{"question": "pr2-q1", "decision": "concede"}') == \
            (200, {"ok": True})
        assert [(m.human, m.node, m.question, m.decision) for m in sent] == \
            [("human", "PLACE-cup", None, None), ("human", None, "pr2-q1", "concede")]
        for bad in (b'{"question": "pr2-q1", "decision": "maybe"}', b'{"node": "PLACE-cup", "question": "q"}',
                    b"[1, 2]", b"not json", b'{"node": "' + b"x" * 5000 + b'"}', b'{"node": "a/b"}'):
            status, _ = await asyncio.to_thread(_post, click, bad)
            assert status == 422, bad
        assert (await asyncio.to_thread(_post, url + "api/person/robot", b'{"node": "PLACE-cup"}'))[0] == 404
        assert (await asyncio.to_thread(_post, finished.url + "api/person/human", b'{"node": "PLACE-cup"}'))[0] == 409
        assert len(sent) == 2
    finally:
        await served.stop()
        await finished.stop()
    assert served.task.done()
