"""A robot's view of a person from world states alone: intent from the hand, placement when the object rests."""

from __future__ import annotations

import numpy as np
import pytest

from agents.watch import PersonWatch
from bus.messages import EffectorState, Pose, WorldState
from perception.intent import min_jerk
from scenarios.schema import SHIPPED, load_scenario

pytestmark = pytest.mark.timeout(30)
SCENARIO = load_scenario(SHIPPED / "human-robot.yaml")
TOP = SCENARIO.world.table_top


def rest(obj: str, xy=None) -> tuple[float, float, float]:
    spec = SCENARIO.objects[obj]
    x, y = xy if xy is not None else spec.start
    return (x, y, TOP + spec.size[2] / 2)


def state(seq: int, t: float, hand, objects: dict) -> WorldState:
    return WorldState(
        seq=seq, sim_time=t, hands={"human": Pose(position=tuple(hand))},
        objects={n: Pose(position=p) for n, p in objects.items()},
        effectors={"pr2": EffectorState(pose=Pose(position=(0, -0.2, 1.1)))},
    )


def test_reach_becomes_the_persons_working_node_then_placement_marks_it_done() -> None:
    watch = PersonWatch(SCENARIO, seed=1)
    objects = {n: rest(n) for n in SCENARIO.objects}
    start = np.array([0.6, 0.0, TOP + 0.12])
    target = np.array(objects["burger"]) + [0, 0, 0.04]
    seq, intents = 0, []
    for i in range(60):
        tau = min(1.0, i / 45)
        hand = start + (target - start) * float(min_jerk(tau))
        seq += 1
        for obs in watch.observe(state(seq, i / 30, hand, objects), robot_working=set()):
            if obs.node:
                intents.append(obs.node)
    assert intents and intents[-1] == "PLACE-burger", intents
    assert watch.models["human"].working_on() == "PLACE-burger"
    assert watch.person_on("PLACE-burger")[0] == "human"
    placed = []
    objects["burger"] = rest("burger", SCENARIO.objects["burger"].goal)
    for k in range(3):
        seq += 1
        for obs in watch.observe(state(seq, 2 + k / 30, start, objects), robot_working=set()):
            placed += obs.placed
    assert placed == ["PLACE-burger"]
    assert watch.models["human"].state_of("PLACE-burger") == "done"


def test_object_still_in_the_hand_or_moved_by_a_robot_is_not_placed() -> None:
    watch = PersonWatch(SCENARIO, seed=2)
    objects = {n: rest(n) for n in SCENARIO.objects}
    objects["cup"] = rest("cup", SCENARIO.objects["cup"].goal)
    on_cup = np.array(objects["cup"]) + [0, 0, 0.06]
    for k in range(3):
        out = watch.observe(state(k + 1, k / 30, on_cup, objects), robot_working=set())
        assert not any(o.placed for o in out)
    far = [0.6, 0.0, TOP + 0.12]
    for k in range(3, 6):
        out = watch.observe(state(k + 1, k / 30, far, objects), robot_working={"PLACE-cup"})
        assert not any(o.placed for o in out)
