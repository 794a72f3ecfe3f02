"""The person's hand in the world: rest pose above the table, real-contact moves independent of speed, grasp only
within reach, every human-robot object placed without sweeping the others; ArmStop halts a robot's command."""

from __future__ import annotations

import asyncio
import itertools
import math
import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from agents.human_policy import carry_path, clearance_lift, reach_path
from bus.config import BusConfig, loopback_endpoint
from bus.messages import ArmStop, HandCommand, HandResult, PickPlace, PickPlaceResult, WorldState
from bus.session import Bus
from bus.vocabulary import HandAction
from grasping.nominal import nominal_grasp
from scenarios.schema import load_scenario, resolve
from tests.conftest import Procs
from world.geometry import half_height, tilt_deg
from world.hand import HandController, build_hands
from world.scene import TIMESTEP, Scene, build_scene

SCENARIO_PATH = resolve("human-robot")
SCENARIO = load_scenario(SCENARIO_PATH)


@pytest.fixture
def world() -> Iterator[tuple[Scene, HandController]]:
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(SCENARIO, client)
        yield scene, build_hands(scene)
    finally:
        p.disconnect(client)


class Sim:
    """Steps a scene with its hands the way the world server does, one command at a time."""

    def __init__(self, scene: Scene, hands: HandController) -> None:
        self.scene, self.hands, self.t, self.n = scene, hands, 0.0, 0

    def run(
        self, action: HandAction, path: np.ndarray | None = None, duration: float = 0.0, obj: str | None = None,
    ) -> HandResult:
        self.n += 1
        cmd = HandCommand(request_id=f"c{self.n}", human="human", action=action,
                          path=[] if path is None else path.tolist(), duration=duration, object=obj)
        out = self.hands.command(cmd, self.t)
        while not any(r.request_id == cmd.request_id for r in out):
            out = self.hands.advance(self.t)
            p.stepSimulation(physicsClientId=self.scene.client)
            self.t += TIMESTEP
        return next(r for r in out if r.request_id == cmd.request_id)

    def pos(self, obj: str) -> np.ndarray:
        pos, _ = p.getBasePositionAndOrientation(self.scene.objects[obj], physicsClientId=self.scene.client)
        return np.asarray(pos)

    def hand(self) -> np.ndarray:
        return np.asarray(self.hands.pose("human").position)

    def tallest(self, exclude: str | None) -> float:
        return max(self.pos(o)[2] + half_height(SCENARIO.objects[o]) for o in SCENARIO.objects if o != exclude)


def _place(sim: Sim, obj: str, rng: np.random.Generator) -> float:
    """Reach, grasp, carry, release, retract like agents.human does; returns the miss from the goal (m)."""
    spec, top = SCENARIO.objects[obj], sim.scene.table_top
    target = sim.pos(obj) + [0, 0, half_height(spec) + 0.015 + 0.01]
    path, dur = reach_path(sim.hand(), target, 0.5, 0.08, 0.1, rng,
                           lift=clearance_lift(sim.hand()[2], target[2], sim.tallest(obj), 0.015, 0.04))
    assert sim.run("move", path, dur).ok
    grasp = sim.run("grasp", obj=obj)
    assert grasp.ok, grasp.detail
    offset = sim.hand() - sim.pos(obj)
    end = np.array([*spec.goal, top + half_height(spec) + 0.005]) + offset
    lift = clearance_lift(sim.hand()[2], end[2], sim.tallest(obj), offset[2] + half_height(spec), 0.06)
    path, dur = carry_path(sim.hand(), end, 0.5, 0.08, 0.1, rng, lift=lift)
    assert sim.run("move", path, dur).ok
    assert sim.run("release").ok
    rest = np.asarray(sim.hands.hands["human"].rest)
    path, dur = reach_path(sim.hand(), rest, 0.5, 0.08, 0.1, rng,
                           lift=clearance_lift(sim.hand()[2], rest[2], sim.tallest(None), 0.015, 0.04))
    sim.run("move", path, dur)
    at = sim.pos(obj)
    orn = p.getBasePositionAndOrientation(sim.scene.objects[obj], physicsClientId=sim.scene.client)[1]
    assert tilt_deg(orn) < 10, f"{obj} put down upright"
    return math.hypot(at[0] - spec.goal[0], at[1] - spec.goal[1])


@pytest.mark.timeout(30)
def test_hand_rests_above_the_table_in_front_of_the_person(world: tuple[Scene, HandController]) -> None:
    scene, hands = world
    hand = hands.hands["human"]
    x, y, z = hand.rest
    assert z == pytest.approx(scene.table_top + 0.12)
    assert 0.55 < x < 0.65 and abs(y) < 1e-6, "0.15 m inside the +x edge (0.75), facing -x"
    for _ in range(240):
        hands.advance(0.0)
        p.stepSimulation(physicsClientId=scene.client)
    assert np.linalg.norm(np.asarray(hands.pose("human").position) - hand.rest) < 0.003, "held in place"


@pytest.mark.timeout(30)
def test_grasp_needs_the_hand_near_and_moves_supersede(world: tuple[Scene, HandController]) -> None:
    sim = Sim(*world)
    far = sim.run("grasp", obj="cup")
    assert not far.ok and "out of reach" in far.detail
    assert not sim.run("grasp", obj="piano").ok
    first = HandCommand(request_id="a", human="human", action="move", path=[(0.5, 0.0, 0.8)], duration=2.0)
    second = HandCommand(request_id="b", human="human", action="move", path=[(0.6, 0.1, 0.75)], duration=0.5)
    assert sim.hands.command(first, 0.0) == []
    out = sim.hands.command(second, 0.1)
    assert [(r.request_id, r.ok, r.detail) for r in out] == [("a", False, "superseded by b")]


@pytest.mark.timeout(30)
def test_hold_stops_the_hand_where_it_is(world: tuple[Scene, HandController]) -> None:
    """A person asked mid-reach holds: the move in flight ends there and the hand stays put, no jump back."""
    sim = Sim(*world)
    start = sim.hand()
    reach = HandCommand(request_id="r", human="human", action="move", path=[tuple(start), (0.0, 0.0, 0.8)],
                        duration=1.0)
    assert sim.hands.command(reach, 0.0) == []
    now = 0.0
    while now < 0.5:
        sim.hands.advance(now)
        p.stepSimulation(physicsClientId=sim.scene.client)
        now += 1 / 240
    at = sim.hand()
    assert np.linalg.norm(at - start) > 0.1, "the reach was under way"
    out = sim.hands.command(HandCommand(request_id="h", human="human", action="hold"), now)
    assert [(r.request_id, r.ok) for r in out] == [("r", False), ("h", True)]
    for _ in range(240):
        sim.hands.advance(now)
        p.stepSimulation(physicsClientId=sim.scene.client)
        now += 1 / 240
    assert np.linalg.norm(sim.hand() - at) < 0.02


@pytest.mark.timeout(60)
@pytest.mark.parametrize("first,then", list(itertools.product(
    itertools.permutations(["burger", "cup"]), itertools.permutations(["teapot", "sugar"]))))
def test_hand_places_every_object_without_sweeping_others(
    world: tuple[Scene, HandController], first: tuple[str, str], then: tuple[str, str],
) -> None:
    sim = Sim(*world)
    rng = np.random.default_rng(0)
    for obj in (*first, *then):
        before = {o: sim.pos(o) for o in SCENARIO.objects if o != obj}
        assert _place(sim, obj, rng) < 0.01, f"{obj} placed at its goal"
        for other, at in before.items():
            assert np.linalg.norm(sim.pos(other) - at) < 0.005, f"placing {obj} disturbed {other}"


def _spacing_ok() -> None:
    pts = [(o, k, xy) for o, s in SCENARIO.objects.items() for k, xy in (("start", s.start), ("goal", s.goal))]
    for (a, ka, pa), (b, kb, pb) in itertools.combinations(pts, 2):
        assert math.dist(pa, pb) >= 0.12, f"{a} {ka} and {b} {kb} closer than 12 cm"


def test_human_robot_spacing() -> None:
    _spacing_ok()


@pytest.mark.timeout(60)
async def test_arm_stop_halts_a_pick_and_place(procs: Procs) -> None:
    endpoint = loopback_endpoint()
    procs.python("-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint, "--team", "stoptest",
                 "--speed", "5", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bus = Bus(BusConfig(connect=(endpoint,)), "stoptest").open()
    states: list[WorldState] = []
    replies: list[PickPlaceResult] = []
    try:
        bus.subscribe(bus.keys.world_state(), WorldState, lambda m, _k: states.append(m))
        bus.subscribe(bus.keys.world_reply("baxter"), PickPlaceResult, lambda m, _k: replies.append(m))

        async def until(cond, timeout: float) -> None:  # noqa: ANN001
            deadline = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < deadline
                await asyncio.sleep(0.05)

        await until(lambda: bool(states), 30)
        assert "human" in states[-1].hands
        team, spec = SCENARIO.robot("baxter"), SCENARIO.objects["cup"]
        pose = states[-1].objects["cup"]
        grasp = nominal_grasp(pose.position, pose.orientation, spec, team.gripper, team.base, SCENARIO.world.table_top)
        goal = (*spec.goal, SCENARIO.world.table_top + half_height(spec))
        bus.publish(bus.keys.world_command("baxter"),
                    PickPlace(request_id="r1", robot="baxter", object="cup", grasp=grasp, goal=goal))
        await until(lambda: states[-1].effectors["baxter"].busy, 10)
        t0 = states[-1].sim_time
        await until(lambda: states[-1].sim_time > t0 + 1.0, 10)
        bus.publish(bus.keys.world_stop("baxter"), ArmStop(robot="baxter", request_id="other"))
        bus.publish(bus.keys.world_stop("baxter"), ArmStop(robot="baxter", request_id="r1"))
        await until(lambda: bool(replies), 20)
        assert [r.outcome for r in replies] == ["stopped"], replies
        assert replies[0].request_id == "r1" and replies[0].object_pose is not None
        assert "back home" in replies[0].detail, replies[0].detail
        assert replies[0].sim_duration < 8.0, "a stop (hold, retreat, home) does not run on"
        n = len(states)
        await until(lambda: len(states) > n + 3, 5)
        assert not states[-1].effectors["baxter"].busy
        cup = states[-1].objects["cup"].position
        assert math.hypot(cup[0] - spec.goal[0], cup[1] - spec.goal[1]) > 0.1, "the cup never reached its goal"
    finally:
        bus.close()


@pytest.mark.timeout(60)
def test_a_person_stands_a_fallen_object_up_and_places_it_upright(world: tuple[Scene, HandController]) -> None:
    sim = Sim(*world)
    cup = sim.scene.objects["cup"]
    at = sim.pos("cup")
    lying = p.getQuaternionFromEuler((math.pi / 2, 0.0, 0.3))
    p.resetBasePositionAndOrientation(cup, (at[0], at[1], sim.scene.table_top + 0.031), lying,
                                      physicsClientId=sim.scene.client)
    for _ in range(120):
        sim.hands.advance(sim.t)
        p.stepSimulation(physicsClientId=sim.scene.client)
        sim.t += TIMESTEP
    assert tilt_deg(p.getBasePositionAndOrientation(cup, physicsClientId=sim.scene.client)[1]) > 80, "lying"
    assert _place(sim, "cup", np.random.default_rng(1)) < 0.01  # _place asserts it ends upright
