"""A person played from the dashboard, as a real process next to a real world server, clicked on over the bus as the
dashboard does: it offers what the task allows, takes a click on one of it as its next behavior (and none other),
puts a robot's question on its prompt, and answers it with the decision clicked, as the DialogAnswer the terminal
mode sends."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from bus.config import loopback_endpoint
from bus.messages import PersonInput, PersonPrompt
from tests.conftest import Procs
from tests.test_human_process import SPEED, Watch, _listening, _scenario


def _click(w: Watch, **what: str) -> None:
    w.bus.publish(w.bus.keys.person_input("human"), PersonInput(human="human", wall_time=time.time(), **what))


@pytest.mark.timeout(40)
async def test_web_person_takes_its_choice_and_answer_from_clicks(tmp_path: Path, procs: Procs) -> None:
    scenario, team = _scenario(tmp_path, ["cup", "sugar"], None, "web"), "web1"
    endpoint, mine = loopback_endpoint(), loopback_endpoint()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs.python("-m", "cli", "world", str(scenario), "--listen", endpoint, "--team", team, "--speed", SPEED, **quiet)
    _listening(endpoint, 20)
    procs.python("-m", "cli", "human", "human", str(scenario), "--connect", endpoint, "--listen", mine, "--team", team,
                 "--seed", "1", "--robots-wait", "0", "--web", **quiet)
    _listening(mine, 20)
    w = Watch((endpoint, mine), team).open()
    prompts: list[PersonPrompt] = []
    w.bus.subscribe(w.bus.keys.person_prompt("human"), PersonPrompt, lambda m, _k: w._add(prompts, m))
    try:
        await w.until(lambda: any(p.choosing and p.choices for p in prompts), 25, "an offer")
        offer = next(p for p in prompts if p.choosing and p.choices)
        assert offer.choices == ["PLACE-cup", "PLACE-sugar"] and offer.contested == {} and offer.question is None
        _click(w, node="PLACE-nothing")  # not an offered behavior: the person says so and waits on
        await w.until(lambda: "not yours" in prompts[-1].note, 10, "the refusal")
        assert prompts[-1].choosing and not w.states_of("reaching")
        _click(w, node="PLACE-sugar")
        await w.until(lambda: bool(w.states_of("reaching")), 10, "the reach")
        assert next(t for t in w.truths if t.state == "reaching").object == "sugar"
        w.ask("q1", "PLACE-sugar", "sugar")
        await w.until(lambda: prompts[-1].question is not None, 10, "the question on the prompt")
        q = prompts[-1].question
        assert q is not None and (q.id, q.robot, q.object, q.timeout_s) == ("q1", "tester", "sugar", 8.0)
        assert not w.answers, "no answer before the click"
        _click(w, question="q0", decision="continue")  # an answer to another question is not this one's
        _click(w, question="q1", decision="concede")
        await w.until(lambda: bool(w.answers), 10, "the answer")
        [a] = w.answers
        assert (a.id, a.human, a.robot, a.node, a.decision, a.timed_out) == \
            ("q1", "human", "tester", "PLACE-sugar", "concede", False)
        await w.until(lambda: bool(w.states_of("conceded")), 10, "the concession")
        # offered again: the cup, not the sugar it gave to the 'robot'
        await w.until(lambda: prompts[-1].choosing and prompts[-1].choices == ["PLACE-cup"], 10, "the next offer")
        assert prompts[-1].question is None
    finally:
        w.bus.close()
