"""The human teammate as a real process next to a real world server (no robots): it places, tells the truth in
order, answers questions once each, concedes when its script says so, and can be played from a pipe on stdin."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from bus.config import BusConfig, loopback_endpoint
from bus.messages import DialogAnswer, HumanTruth, Question, WorldState
from bus.session import Bus
from tests.conftest import Procs

SPEED = "5"
# With no robot to wait for, a person starts as soon as it has a world state; its first scripted reach waits this
# long (simulated s, 2 s of wall time at SPEED) so that the test's peer, which connects once the person listens, is
# on the bus before the reach it watches for.
WATCH_CONNECT_SIM_S = 10.0


def _scenario(tmp_path: Path, objects: list[str], script: list[dict] | None, name: str) -> Path:
    specs = {
        "cup": {"shape": "cylinder", "size": [0.06, 0.06, 0.09], "mass": 0.2, "start": [0.05, 0.18],
                "goal": [0.32, 0.08]},
        "sugar": {"shape": "cylinder", "size": [0.055, 0.055, 0.08], "mass": 0.15, "start": [0.08, -0.08],
                  "goal": [0.32, -0.08]},
    }
    policy: dict = {"reaction_s": 0.3, "reaction_sd": 0.05, "answer_delay_s": 0.5, "answer": "continue"}
    if script is not None:
        policy["script"] = [{"wait_s": WATCH_CONNECT_SIM_S, **script[0]}, *script[1:]]
    task = ({"type": "PLACE", "object": objects[0]} if len(objects) == 1 else
            {"type": "AND", "name": "all", "children": [{"type": "PLACE", "object": o} for o in objects]})
    data = {
        "name": name,
        "objects": {o: specs[o] for o in objects},
        "teammates": [{"name": "pr2", "base": [0.0, -0.62, 90.0], "gripper": {"orientation": "sideways"},
                       "camera": {"hz": 0}}],
        "humans": [{"name": "human", "base": [0.85, 0.0, 180.0], "policy": policy}],
        "task": task,
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class Watch:
    """The test's bus connection (a peer connected to the world and to the person): world states, the person's
    truth and the answers a fake robot 'tester' gets."""

    def __init__(self, endpoints: tuple[str, ...], team: str) -> None:
        self.bus = Bus(BusConfig(connect=endpoints), team)
        self.states: list[WorldState] = []
        self.truths: list[HumanTruth] = []
        self.answers: list[DialogAnswer] = []
        self.changed = asyncio.Event()

    def open(self) -> Watch:
        self.bus.open()
        k = self.bus.keys
        self.bus.subscribe(k.world_state(), WorldState, lambda m, _k: self._add(self.states, m))
        self.bus.subscribe(k.truth("human"), HumanTruth, lambda m, _k: self._add(self.truths, m))
        self.bus.subscribe(k.answer("tester"), DialogAnswer, lambda m, _k: self._add(self.answers, m))
        return self

    def _add(self, where: list, msg: object) -> None:
        where.append(msg)
        self.changed.set()

    async def until(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out waiting for {what}; truths {[t.state for t in self.truths]}")
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), min(left, 0.5))
            except TimeoutError:
                pass

    def ask(self, qid: str, node: str, obj: str) -> None:
        q = Question(id=qid, robot="tester", human="human", node=node, object=obj, wall_time=time.time())
        self.bus.publish(self.bus.keys.question("human"), q)

    def states_of(self, *states: str) -> list[str]:
        return [t.state for t in self.truths if t.state in states]


def _listening(endpoint: str, timeout: float) -> None:
    """Wait until the world accepts connections (a router connecting too early waits out Zenoh's retry backoff)."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            assert time.monotonic() < deadline, f"world never listened on {endpoint}"
            time.sleep(0.05)


def _start(procs: Procs, scenario: Path, team: str, interactive: bool = False) -> tuple[Watch, subprocess.Popen]:
    """The world and the person (connected to the world, listening itself), then the test's peer connected to both."""
    endpoint, mine = loopback_endpoint(), loopback_endpoint()
    procs.python("-m", "cli", "world", str(scenario), "--listen", endpoint, "--team", team,
                 "--speed", SPEED, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _listening(endpoint, 20)
    args = ["-m", "cli", "human", "human", str(scenario), "--connect", endpoint,
            "--listen", mine,
            "--team", team, "--seed", "1", "--robots-wait", "0"]
    if interactive:
        proc = subprocess.Popen([sys.executable, *args, "--interactive"], cwd=Path(__file__).resolve().parents[1],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        procs.items.append(proc)
    else:
        proc = procs.python(*args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _listening(mine, 20)
    return Watch((endpoint, mine), team).open(), proc


async def _wait_exit(proc: subprocess.Popen, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while proc.poll() is None:
        assert time.monotonic() < deadline, "human process did not exit"
        await asyncio.sleep(0.1)
    return proc.returncode


@pytest.mark.timeout(40)
async def test_human_alone_places_tells_truth_and_answers_once(tmp_path: Path, procs: Procs) -> None:
    scenario = _scenario(tmp_path, ["cup"], [{"object": "cup", "answer": "continue"}], "one")
    w, human = _start(procs, scenario, "hum1")
    try:
        await w.until(lambda: "reaching" in w.states_of("reaching"), 25, "a reach")
        w.ask("q1", "PLACE-cup", "cup")
        w.ask("q1", "PLACE-cup", "cup")
        w.ask("q2", "PLACE-sugar", "sugar")
        await w.until(lambda: "done" in w.states_of("done"), 20, "the task done")
        assert await _wait_exit(human, 10) == 0
        assert w.states_of("reaching", "carrying", "placed", "done") == ["reaching", "carrying", "placed", "done"]
        by_id = {a.id: a for a in w.answers}
        assert len(w.answers) == 2, "each question answered exactly once"
        assert by_id["q1"].decision == "continue" and by_id["q1"].node == "PLACE-cup"
        assert by_id["q2"].decision == "concede", "not what the person is doing"
        n = len(w.states)
        await w.until(lambda: len(w.states) > n + 3, 5, "fresh world states")
        cup = w.states[-1].objects["cup"].position
        assert abs(cup[0] - 0.32) < 0.05 and abs(cup[1] - 0.08) < 0.05 and cup[2] < 0.625 + 0.06
        assert "human" in w.states[-1].hands
    finally:
        w.bus.close()


@pytest.mark.timeout(40)
async def test_conceding_stops_the_reach_and_the_person_moves_on(tmp_path: Path, procs: Procs) -> None:
    scenario = _scenario(tmp_path, ["cup", "sugar"], [{"object": "cup", "answer": "concede"}], "two")
    w, _human = _start(procs, scenario, "hum2")
    try:
        await w.until(lambda: bool(w.states_of("reaching")), 25, "a reach")
        first = next(t for t in w.truths if t.state == "reaching")
        assert first.object == "cup"
        w.ask("q1", "PLACE-cup", "cup")
        await w.until(lambda: bool(w.answers), 10, "an answer")
        assert w.answers[0].decision == "concede"
        await w.until(lambda: bool(w.states_of("conceded")), 10, "the concession")
        await w.until(lambda: any(t.state == "reaching" and t.object == "sugar" for t in w.truths), 15, "the sugar")
        cup = w.states[-1].objects["cup"].position
        assert abs(cup[0] - 0.05) < 0.02 and abs(cup[1] - 0.18) < 0.02, "the conceded cup stays where it was"
        assert "carrying" not in [t.state for t in w.truths if t.object == "cup"]
    finally:
        w.bus.close()


@pytest.mark.timeout(40)
async def test_interactive_person_chooses_from_stdin(tmp_path: Path, procs: Procs) -> None:
    scenario = _scenario(tmp_path, ["cup", "sugar"], None, "tty")
    w, human = _start(procs, scenario, "hum3", interactive=True)
    try:
        assert human.stdin is not None and human.stdout is not None
        human.stdin.write("x\n")
        human.stdin.write("1\n")
        human.stdin.flush()
        # the first truths can go out before this watch's subscription reaches the person (seen on a slow machine)
        acting = ("reaching", "carrying", "placed")
        await w.until(lambda: bool(w.states_of(*acting)), 25, "a reach")
        assert next(t for t in w.truths if t.state in acting).object == "cup", "option 1 is the cup"

        def near_cup() -> bool:
            for s in w.states:
                if "human" in s.hands:
                    h, c = s.hands["human"].position, s.objects["cup"].position
                    if sum((a - b) ** 2 for a, b in zip(h, c, strict=True)) ** 0.5 < 0.08:
                        return True
            return False

        await w.until(near_cup, 10, "the hand at the cup")
        await w.until(lambda: bool(w.states_of("placed")), 15, "the cup placed")
        human.stdin.close()
        assert await _wait_exit(human, 10) == 0
        out = human.stdout.read()
        assert "1. cup" in out and "please type a number" in out and "giving up" in out
    finally:
        w.bus.close()
