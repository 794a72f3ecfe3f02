"""How arms share the table, in an in-process world server whose bus records instead of sending: parking
(``WorldSpec.park_s``: an arm that has put an object down waits risen above it, not busy, then goes home, or
sets out via home when commanded), and waiting to set out while another arm's hand is near the object."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from bus.messages import PickPlace, PickPlaceResult
from bus.session import Bus
from grasping.nominal import nominal_grasp
from scenarios.goals import rest_height
from scenarios.schema import Scenario, load_scenario, resolve
from tests.in_process import served_world
from world.arms import arm_model
from world.scene import TIMESTEP
from world.server import WorldServer

HOME = np.asarray(arm_model("panda").home)
BASE: Scenario = load_scenario(resolve("multi-robot-1"))
PARK_SIM_S = 2.0


class Replies:
    """Stands in for Zenoh under an unopened Bus: keeps the world's replies to pick-and-place commands."""

    def __init__(self, bus: Bus) -> None:
        self.got: list[PickPlaceResult] = []
        bus.put = self.put  # type: ignore[method-assign]  # the test double records this one bus's puts

    def put(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        if "/world/reply/" in key:
            self.got.append(PickPlaceResult.model_validate_json(payload))


def _served(scenario: Scenario) -> Iterator[tuple[WorldServer, Replies]]:
    with served_world(scenario, "parktest") as server:
        yield server, Replies(server.bus)


@pytest.fixture
def served() -> Iterator[tuple[WorldServer, Replies]]:
    yield from _served(BASE.model_copy(update={"world": BASE.world.model_copy(update={"park_s": PARK_SIM_S})}))


def _command(server: WorldServer, robot: str, obj: str, rid: str) -> None:
    scenario = server.scene.scenario
    pos, orn = p.getBasePositionAndOrientation(server.scene.objects[obj], physicsClientId=server.scene.client)
    spec, team = scenario.objects[obj], scenario.robot(robot)
    grasp = nominal_grasp(pos, orn, spec, team.gripper, team.base, scenario.world.table_top)
    goal = (spec.goal[0], spec.goal[1], rest_height(scenario, obj))
    server.on_command(PickPlace(request_id=rid, robot=robot, object=obj, grasp=grasp, goal=goal),
                      f"hrteam/parktest/world/command/{robot}")


def _until_reply(server: WorldServer, replies: Replies, rid: str, sim_s: float = 60.0) -> PickPlaceResult:
    for _ in range(int(sim_s / TIMESTEP / 8)):
        server.step(8)
        done = [r for r in replies.got if r.request_id == rid]
        if done:
            return done[0]
    raise AssertionError(f"no reply to {rid} in {sim_s} simulated seconds")


def _joints(server: WorldServer, robot: str) -> np.ndarray:
    r = server.scene.robots[robot]
    return np.array([s[0] for s in p.getJointStates(r.body, list(r.arm_joints), physicsClientId=server.scene.client)])


@pytest.mark.timeout(120)
def test_an_arm_parks_above_what_it_put_down_then_goes_home(served: tuple[WorldServer, Replies]) -> None:
    server, replies = served
    _command(server, "baxter", "cup", "b1")
    result = _until_reply(server, replies, "b1")
    assert result.outcome == "placed", result.detail
    gx, gy = server.scene.scenario.objects["cup"].goal
    hand = server.state().effectors["baxter"]
    assert not hand.busy, "a parked arm is free for its robot's next command"
    assert "baxter" in server.parked
    x, y, z = hand.pose.position
    assert math.hypot(x - gx, y - gy) < 0.06, "the robot chooses its next object from where it put the cup"
    assert z > server.scene.table_top + 0.09, "risen above the cup"
    assert float(np.max(np.abs(_joints(server, "baxter") - HOME))) > 0.3

    server.step(int(PARK_SIM_S / TIMESTEP) + 8)
    assert server.parked["baxter"].homing is not None, "the wait is over: it sets out for home"
    for _ in range(2000):
        if "baxter" not in server.parked:
            break
        server.step(8)
    assert "baxter" not in server.parked
    assert float(np.max(np.abs(_joints(server, "baxter") - HOME))) < 0.02


@pytest.mark.timeout(120)
def test_a_parked_arm_sets_out_via_home_when_commanded(served: tuple[WorldServer, Replies]) -> None:
    server, replies = served
    _command(server, "baxter", "sandwich", "b1")
    assert _until_reply(server, replies, "b1").outcome == "placed"
    assert "baxter" in server.parked
    _command(server, "baxter", "apple", "b2")
    assert "baxter" not in server.parked
    job = server.jobs["baxter"]
    assert job.arm.leaving and job.since is not None
    assert server.state().effectors["baxter"].busy
    passed_home = False
    for _ in range(4000):
        server.step(8)
        if "baxter" in server.jobs and not server.jobs["baxter"].arm.leaving:
            passed_home = passed_home or float(np.max(np.abs(_joints(server, "baxter") - HOME))) < 0.05
        if any(r.request_id == "b2" for r in replies.got):
            break
    second = next(r for r in replies.got if r.request_id == "b2")
    assert second.outcome == "placed", second.detail
    assert passed_home, "from the park the arm first went home"


@pytest.mark.timeout(120)
def test_a_moving_arm_waits_for_a_parked_one_to_leave(served: tuple[WorldServer, Replies]) -> None:
    """A parked arm is no obstacle in the other's planner: an arm coming near it holds until it has gone. Here
    pr2 reaches for the cup under the hand baxter parked above it."""
    server, replies = served
    _command(server, "baxter", "cup", "b1")
    assert _until_reply(server, replies, "b1").outcome == "placed"
    _command(server, "pr2", "cup", "p1")
    held: list[tuple[bool, bool]] = []  # (pr2 holds, baxter still parked or homing), per 8 steps
    for _ in range(8000):
        server.step(8)
        held.append(("pr2" in server.held, "baxter" in server.parked))
        if any(r.request_id == "p1" for r in replies.got):
            break
    result = next(r for r in replies.got if r.request_id == "p1")
    assert result.outcome == "placed", result.detail
    assert (True, True) in held, "pr2 came near the parked arm and held"
    assert (True, False) not in held, "and held only while baxter's arm was there"


@pytest.fixture
def paper_1() -> Iterator[tuple[WorldServer, Replies]]:
    yield from _served(load_scenario(resolve("paper-1")))


def _hand(server: WorldServer, robot: str) -> np.ndarray:
    r = server.scene.robots[robot]
    return np.asarray(p.getLinkState(r.body, r.model.frame_link, computeForwardKinematics=True,
                                     physicsClientId=server.scene.client)[4])


@pytest.mark.timeout(120)
def test_an_arm_waits_to_set_out_while_another_hand_is_near_its_object(paper_1: tuple[WorldServer, Replies]) -> None:
    """paper-1's apple stands 17 cm from the teapot: baxter, commanded the apple while pr2's hand is at the teapot,
    stays home until pr2 has carried the teapot away, so neither arm brushes the other's object."""
    server, replies = paper_1
    apple_at, _ = p.getBasePositionAndOrientation(server.scene.objects["apple"], physicsClientId=server.scene.client)
    apple = np.asarray(apple_at)
    _command(server, "pr2", "teapot", "p1")
    for _ in range(4000):
        server.step(8)
        if float(np.linalg.norm(_hand(server, "pr2") - apple)) < 0.18:
            break
    _command(server, "baxter", "apple", "b1")
    waited = 0
    for _ in range(8000):
        server.step(8)
        arm = server.jobs["baxter"].arm if "baxter" in server.jobs else None
        if arm is not None and not arm.set_out:
            assert "baxter" in server.held
            waited += 1
        elif arm is not None:
            assert float(np.linalg.norm(_hand(server, "pr2") - apple)) >= 0.2 or "pr2" not in server.jobs, \
                "set out only once pr2's hand had left the apple"
        if {r.request_id for r in replies.got} >= {"p1", "b1"}:
            break
    outcomes = {r.request_id: (r.outcome, r.detail) for r in replies.got}
    assert outcomes["p1"][0] == "placed", outcomes
    assert outcomes["b1"][0] == "placed", outcomes
    assert waited > 10, "baxter waited at home"
