"""The world server as a real OS process: steady WorldState, pick-and-place over the bus, busy and bad input."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from itertools import pairwise
from pathlib import Path

import pytest

from bus.config import BusConfig, loopback_endpoint
from bus.messages import PickPlace, PickPlaceResult, WorldState
from bus.session import Bus
from grasping.nominal import nominal_grasp
from scenarios.goals import rest_height
from scenarios.schema import load_scenario, resolve

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_PATH = resolve("multi-robot-1")
SCENARIO = load_scenario(SCENARIO_PATH)
TEAM = "worldtest"
SPEED = 20.0


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    endpoint = loopback_endpoint()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint,
         "--team", TEAM, "--speed", str(SPEED)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        yield endpoint
        assert proc.poll() is None, "world server died"
        proc.terminate()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stderr is not None:
            proc.stderr.close()


class Probe:
    """A test-side bus connection collecting world states and replies."""

    def __init__(self, endpoint: str) -> None:
        self.bus = Bus(BusConfig(connect=(endpoint,)), TEAM)
        self.states: list[tuple[float, WorldState]] = []
        self.replies: list[PickPlaceResult] = []
        self.changed = asyncio.Event()

    def open(self) -> Probe:
        self.bus.open()
        self.bus.subscribe(self.bus.keys.world_state(), WorldState, self._state)
        for robot in ("pr2", "baxter"):
            self.bus.subscribe(self.bus.keys.world_reply(robot), PickPlaceResult, self._reply)
        return self

    def _state(self, msg: WorldState, key: str) -> None:
        self.states.append((time.monotonic(), msg))
        self.changed.set()

    def _reply(self, msg: PickPlaceResult, key: str) -> None:
        self.replies.append(msg)
        self.changed.set()

    async def until(self, cond: Callable[[], bool], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), min(left, 0.5))
            except TimeoutError:
                pass

    def reply(self, request_id: str) -> PickPlaceResult | None:
        return next((r for r in self.replies if r.request_id == request_id), None)

    def result(self, request_id: str) -> PickPlaceResult:
        """The reply to ``request_id``, which the test has already waited for."""
        got = self.reply(request_id)
        assert got is not None, f"no reply to {request_id}"
        return got


@pytest.fixture
async def probe(server: str) -> AsyncIterator[Probe]:
    pr = Probe(server).open()
    try:
        await pr.until(lambda: len(pr.states) > 0, 30)
        yield pr
    finally:
        pr.bus.close()


@pytest.mark.timeout(60)
async def test_world_state_arrives_steadily(probe: Probe) -> None:
    start = len(probe.states)
    await asyncio.sleep(2.0)
    window = probe.states[start:]
    assert len(window) >= 15, f"{len(window)} states in 2 s at 30 Hz (a loaded 2-core machine still gives half)"
    seqs = [s.seq for _, s in window]
    assert seqs == sorted(seqs)
    gaps = [b[0] - a[0] for a, b in pairwise(window)]
    assert max(gaps) < 0.5
    last = window[-1][1]
    assert set(last.objects) == set(SCENARIO.objects)
    assert set(last.effectors) == {"pr2", "baxter"}
    assert last.sim_time - window[0][1].sim_time > 2.0 * 1.5


def _command(state: WorldState, robot: str, obj: str, request_id: str) -> PickPlace:
    team = SCENARIO.robot(robot)
    spec = SCENARIO.objects[obj]
    pose = state.objects[obj]
    grasp = nominal_grasp(pose.position, pose.orientation, spec, team.gripper, team.base, SCENARIO.world.table_top)
    goal = (spec.goal[0], spec.goal[1], rest_height(SCENARIO, obj))
    return PickPlace(request_id=request_id, robot=robot, object=obj, grasp=grasp, goal=goal)


@pytest.mark.timeout(60)
async def test_pick_place_busy_and_bad_input(probe: Probe) -> None:
    keys = probe.bus.keys
    probe.bus.session.put(keys.world_command("baxter"), b"{not json")
    probe.bus.session.put(keys.world_command("baxter"), b'{"request_id": "x", "robot": "baxter"}')
    state = probe.states[-1][1]
    probe.bus.publish(keys.world_command("baxter"), _command(state, "baxter", "cup", "r1"))
    await probe.until(lambda: any(s.effectors["baxter"].busy for _, s in probe.states[-3:]), 10)
    probe.bus.publish(keys.world_command("baxter"), _command(state, "baxter", "sugar", "r2"))
    bad = _command(state, "baxter", "cup", "r3").model_copy(update={"object": "piano"})
    probe.bus.publish(keys.world_command("baxter"), bad)
    await probe.until(lambda: probe.reply("r2") is not None and probe.reply("r3") is not None, 10)
    assert probe.result("r2").outcome == "busy"
    assert probe.result("r3").outcome == "rejected"
    await probe.until(lambda: probe.reply("r1") is not None, 40)
    done = probe.result("r1")
    assert done.outcome == "placed", done.detail
    gx, gy = SCENARIO.objects["cup"].goal
    assert done.object_pose is not None
    assert abs(done.object_pose.position[0] - gx) < 0.05 and abs(done.object_pose.position[1] - gy) < 0.05
    assert done.sim_duration > 1.0
    n = len(probe.states)
    await probe.until(lambda: len(probe.states) > n + 5, 5)
    final = probe.states[-1][1]
    assert not final.effectors["baxter"].busy
    assert abs(final.objects["cup"].position[0] - gx) < 0.05
