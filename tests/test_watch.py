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
    on = watch.person_on("PLACE-burger")
    assert on is not None and on[0] == "human"
    placed: list[str] = []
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


def test_hand_going_home_past_an_object_is_withdrawing_not_reaching() -> None:
    """After placing the cup the hand returns to its rest over the sugar, which lies on the way: no intent."""
    from agents.human import GRASP_GAP, HAND_HALF, REACH_MIN_LIFT
    from agents.human_policy import clearance_lift, reach_path

    policy = SCENARIO.humans[0].policy
    cup = SCENARIO.objects["cup"]
    home = np.array([0.6, 0.0, TOP + 0.12])
    start = np.array([*cup.goal, TOP + cup.size[2] + HAND_HALF + GRASP_GAP])
    tallest = max(TOP + o.size[2] for o in SCENARIO.objects.values())
    false_intents = []
    for trial in range(12):
        rng = np.random.default_rng(trial)
        watch = PersonWatch(SCENARIO, seed=trial)
        watch.mark_done("PLACE-cup", "human")
        objects = {n: rest(n) for n in SCENARIO.objects}
        objects["cup"] = rest("cup", cup.goal)
        lift = clearance_lift(start[2], home[2], tallest, HAND_HALF, REACH_MIN_LIFT)
        path, duration = reach_path(start, home, policy.reach_speed, policy.curvature, policy.timing_noise, rng,
                                    lift=lift)
        times = np.arange(0.0, duration + 0.5, 1 / 30)
        for seq, t in enumerate(times, 1):
            hand = path[min(int(t / duration * (len(path) - 1)), len(path) - 1)]
            seen = watch.observe(state(seq, float(t), hand, objects), set())
            false_intents += [(trial, o.node) for o in seen if o.node]
    assert false_intents == []


@pytest.mark.parametrize("in_a_robots_hand", [False, True])
def test_an_object_up_in_a_robots_hand_is_no_intent(in_a_robots_hand: bool) -> None:
    """A hand heading for the burger while a robot carries it: a person waits for the robot to let go, so the
    carried burger is no candidate (carried across a reach it used to look approached); resting, it is."""
    watch = PersonWatch(SCENARIO, seed=3)
    objects = {n: rest(n) for n in SCENARIO.objects}
    start = np.array([0.6, 0.0, TOP + 0.12])
    burger = np.array(objects["burger"]) + ([0, 0, 0.20] if in_a_robots_hand else [0, 0, 0])
    objects["burger"] = tuple(burger)
    target = burger + [0, 0, 0.04]
    short = target + 0.12 * (start - target) / np.linalg.norm(start - target)  # the first part of a reach
    intents = []
    for i in range(60):
        hand = start + (short - start) * float(min_jerk(min(1.0, i / 45)))
        for obs in watch.observe(state(i + 1, i / 30, hand, objects), robot_working=set()):
            if obs.node:
                intents.append(obs.node)
    assert ("PLACE-burger" in intents) is not in_a_robots_hand, intents
