"""The run checker catches each kind of violation in a hand-made event log, and passes a correct one."""

from __future__ import annotations

import pytest

from agents.invariants import allocation, check
from scenarios.schema import SHIPPED, load_scenario

pytestmark = pytest.mark.timeout(30)
TASK = load_scenario(SHIPPED / "multi-robot-1.yaml").task


def work(agent: str, node: str, start: float, end: float, done: bool = True) -> list[dict]:
    return [
        {"t": start, "agent": agent, "node": node, "state": "working"},
        {"t": end, "agent": agent, "node": node, "state": "done" if done else "inactive", "by": agent},
    ]


def good_run() -> list[dict]:
    return (
        work("pr2", "PLACE-cup", 0, 5)
        + work("baxter", "PLACE-sandwich", 0, 6)
        + work("pr2", "PLACE-sugar", 6, 10)
        + work("baxter", "PLACE-teapot", 7, 12)
        + work("pr2", "PLACE-orange", 11, 15)
        + work("baxter", "PLACE-burger", 16, 20)
    )


def kinds(events) -> set[str]:
    return {v.kind for v in check(TASK, events)}


def test_correct_run_passes() -> None:
    assert check(TASK, good_run()) == []
    assert allocation(good_run())["PLACE-teapot"] == "baxter"


def test_overlap_detected() -> None:
    assert "overlap" in kinds(good_run() + work("baxter", "PLACE-cup", 4, 8, done=False))


def test_done_twice_detected() -> None:
    assert "done-twice" in kinds(good_run() + work("baxter", "PLACE-cup", 30, 35))


def test_then_order_detected() -> None:
    events = [e for e in good_run() if e["node"] != "PLACE-burger"] + work("baxter", "PLACE-burger", 9, 12)
    assert "then-order" in kinds(events)


def test_or_exclusivity_detected() -> None:
    assert "or-exclusive" in kinds(good_run() + work("baxter", "PLACE-apple", 21, 25))


def test_incomplete_detected() -> None:
    events = [e for e in good_run() if e["node"] != "PLACE-burger"]
    assert kinds(events) == {"incomplete"}


def test_a_person_and_a_robot_may_share_a_behavior_only_for_a_dialog_in_the_worlds_clock() -> None:
    """Person-robot overlaps are measured in simulated time: a world that falls behind wall time under load
    must not turn a short dialog into a violation, and a long overlap in the world's clock is one."""
    def shared(sim_end: float) -> list[dict]:
        robot = [{"t": 0.5, "sim_time": 2.0, "agent": "baxter", "node": "PLACE-cup", "state": "working"},
                 {"t": 5.0, "sim_time": 20.0, "agent": "baxter", "node": "PLACE-cup", "state": "done", "by": "baxter"}]
        person = [{"t": 1.0, "sim_time": 3.0, "agent": "human", "node": "PLACE-cup", "state": "working"},
                  {"t": 4.5, "sim_time": sim_end, "agent": "human", "node": "PLACE-cup", "state": "inactive"}]
        return [e for e in good_run() if e["node"] != "PLACE-cup"] + robot + person

    # 3.5 s of wall, 1 s simulated
    assert check(TASK, shared(sim_end=4.0), people={"human"}, person_overlap_s=3.0) == []
    assert [v.kind for v in check(TASK, shared(sim_end=8.0), people={"human"}, person_overlap_s=3.0)] == ["overlap"]
    no_clock = [{k: v for k, v in e.items() if k != "sim_time"} for e in shared(sim_end=4.0)]
    assert [v.kind for v in check(TASK, no_clock, people={"human"}, person_overlap_s=3.0)] == ["overlap"]
