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
