"""agents.feasibility: which pending behaviors nobody on the team can do, and what the tree makes of them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agents.feasibility import ZEROED_SIM_S, ObjectPose, Stillness, TableView, ZeroClock, judge
from agents.robot import IMPOSSIBLE_HOLD_SIM_S, RobotTeammate, TaskImpossible
from agents.tree import TaskTree
from bus.config import BusConfig
from bus.messages import WorldState
from bus.session import Bus
from scenarios.goals import rest_height
from scenarios.schema import Scenario, load_scenario

# THEN(AND(cup, burger), OR(sugar, apple)); the apple is a sphere
SCENARIO = load_scenario(Path(__file__).parent / "scenarios" / "two-robots-small.yaml")
GRASPING = SCENARIO.model_copy(update={"metric": SCENARIO.metric.model_copy(update={"mode": "distance-and-grasp"})})
UPRIGHT = (0.0, 0.0, 0.0, 1.0)
ON_ITS_SIDE = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))
ROBOTS = frozenset({"pr2", "baxter"})


Placed = tuple[tuple[float, float, float], tuple[float, ...]]


def poses(scenario: Scenario = SCENARIO, **changed: Placed) -> dict[str, ObjectPose]:
    """Every object standing at its start, but those ``changed`` (name=(position, orientation))."""
    out = {}
    for name, spec in scenario.objects.items():
        position, orientation = changed.get(name, ((*spec.start, rest_height(scenario, name)), UPRIGHT))
        out[name] = ObjectPose(position, orientation)
    return out


def tipped(name: str, scenario: Scenario = SCENARIO) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    x, y = scenario.objects[name].start
    return (x, y, scenario.world.table_top + 0.03), ON_ITS_SIDE


def off_table(name: str) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    x, y = SCENARIO.objects[name].start
    return (x, y, 0.04), UPRIGHT


def tree() -> TaskTree:
    return TaskTree.from_spec(SCENARIO.task)


def test_a_table_as_it_starts_is_possible() -> None:
    assert judge(tree(), SCENARIO, TableView(poses(), ROBOTS)).possible


def test_a_tipped_object_waits_for_a_robot_that_can_stand_it_up_and_is_named_once_none_can() -> None:
    assert judge(tree(), SCENARIO, TableView(poses(cup=tipped("cup")), ROBOTS)).possible
    gave_up = {r: frozenset({"PLACE-cup"}) for r in ROBOTS}
    verdict = judge(tree(), SCENARIO, TableView(poses(cup=tipped("cup")), ROBOTS, gave_up=gave_up))
    assert not verdict.possible
    assert [(b.object, b.behavior) for b in verdict.blocked] == [("cup", "PLACE-cup")]
    assert "cup tipped over (90 deg), is beyond every live robot" in verdict.message()
    assert "PLACE-cup cannot be done" in verdict.message()
    zero = TableView(poses(GRASPING, cup=tipped("cup", GRASPING)), ROBOTS,
                     zeroed({"pr2": ZEROED_SIM_S, "baxter": ZEROED_SIM_S}, "cup"), grasp_mode=True)
    assert not judge(tree(), GRASPING, zero).possible, "scored 0 by every live robot: none can stand it up"
    one = TableView(poses(GRASPING, cup=tipped("cup", GRASPING)), ROBOTS, zeroed({"pr2": ZEROED_SIM_S}, "cup"),
                    grasp_mode=True)
    assert judge(tree(), GRASPING, one).possible, "baxter scores it: it can stand it up"


def test_an_object_off_the_table_is_impossible_even_with_people() -> None:
    verdict = judge(tree(), SCENARIO, TableView(poses(burger=off_table("burger")), ROBOTS, people=True))
    assert not verdict.possible and "burger fell off the table" in verdict.message()


def test_a_person_can_stand_a_tipped_object_up() -> None:
    assert judge(tree(), SCENARIO, TableView(poses(cup=tipped("cup")), ROBOTS, people=True)).possible


def test_a_done_behavior_is_fine_whatever_its_object_looks_like() -> None:
    t = tree()
    t.set_done("PLACE-cup", "pr2")
    view = TableView(poses(cup=off_table("cup"), sugar=off_table("sugar"), apple=off_table("apple")), ROBOTS)
    assert not judge(t, SCENARIO, view).possible
    t.set_done("PLACE-sugar", "baxter")
    assert judge(t, SCENARIO, view).possible


def test_a_robot_working_on_a_tipped_object_keeps_it_possible_but_not_a_fallen_one() -> None:
    """It may be standing it up; the world will say how it went. Off the table, nobody reaches it."""
    t = tree()
    t.set_working("PLACE-cup", "baxter")
    gave_up = {"pr2": frozenset({"PLACE-cup"})}
    assert judge(t, SCENARIO, TableView(poses(cup=tipped("cup")), ROBOTS, gave_up=gave_up)).possible
    assert not judge(t, SCENARIO, TableView(poses(cup=off_table("cup")), ROBOTS)).possible


def test_a_tipped_object_held_up_in_a_hand_is_not_judged() -> None:
    x, y = SCENARIO.objects["cup"].start
    held = ((x, y, rest_height(SCENARIO, "cup") + 0.2), ON_ITS_SIDE)
    assert judge(tree(), SCENARIO, TableView(poses(cup=held), ROBOTS)).possible


def test_an_or_needs_one_possible_alternative() -> None:
    assert judge(tree(), SCENARIO, TableView(poses(sugar=off_table("sugar")), ROBOTS)).possible
    verdict = judge(tree(), SCENARIO, TableView(poses(sugar=off_table("sugar"), apple=off_table("apple")), ROBOTS))
    assert not verdict.possible
    assert {b.object for b in verdict.blocked} == {"sugar", "apple"}


def test_a_later_then_step_blocks_the_task_before_its_turn() -> None:
    """THEN needs every unfinished child possible: the OR's failure is known while the AND is still pending."""
    verdict = judge(tree(), SCENARIO, TableView(poses(sugar=off_table("sugar"), apple=off_table("apple")), ROBOTS))
    assert not verdict.possible and "cup" not in verdict.message()


def test_a_sphere_is_never_tipped() -> None:
    x, y = SCENARIO.objects["apple"].start
    rolled = ((x, y, rest_height(SCENARIO, "apple")), ON_ITS_SIDE)
    t = tree()
    t.set_done("PLACE-cup", "pr2")
    t.set_done("PLACE-burger", "pr2")
    gave_up = {r: frozenset({"PLACE-apple"}) for r in ROBOTS}
    view = TableView(poses(apple=rolled, sugar=off_table("sugar")), ROBOTS, gave_up=gave_up)
    message = judge(t, SCENARIO, view).message()
    assert "apple is beyond every live robot" in message and "tipped" not in message


def zeroed(seconds: dict[str, float], obj: str = "burger") -> dict[str, dict[str, float]]:
    return {robot: {obj: s} for robot, s in seconds.items()}


@pytest.mark.parametrize(("seconds", "possible"), [
    ({"pr2": ZEROED_SIM_S, "baxter": ZEROED_SIM_S + 3}, False),  # every live robot, long enough
    ({"pr2": ZEROED_SIM_S, "baxter": ZEROED_SIM_S - 0.5}, True),  # not long enough for one of them
    ({"pr2": ZEROED_SIM_S + 9}, True),  # baxter scores it (or has no scores yet): it may grasp it
])
def test_zeroed_by_every_live_robot_for_long_enough(seconds: dict[str, float], possible: bool) -> None:
    verdict = judge(tree(), GRASPING, TableView(poses(GRASPING), ROBOTS, zeroed(seconds), grasp_mode=True))
    assert verdict.possible is possible
    if not possible:
        assert [b.object for b in verdict.blocked] == ["burger"] and "beyond every live robot" in verdict.message()


def test_zeroed_counts_only_the_live_robots() -> None:
    """baxter is dead: pr2 alone scoring the burger 0 is enough."""
    view = TableView(poses(GRASPING), frozenset({"pr2"}), zeroed({"pr2": ZEROED_SIM_S, "baxter": 0.0}),
                     grasp_mode=True)
    assert not judge(tree(), GRASPING, view).possible


@pytest.mark.parametrize("change", ["distance mode", "person", "done", "working"])
def test_zeroed_does_not_count_in_distance_mode_with_a_person_once_done_or_while_worked_on(change: str) -> None:
    t = tree()
    if change == "done":
        t.set_done("PLACE-burger", "pr2")
    if change == "working":  # the world will say how the pick went
        t.set_working("PLACE-burger", "pr2")
    view = TableView(poses(GRASPING), ROBOTS, zeroed({"pr2": 60.0, "baxter": 60.0}), people=change == "person",
                     grasp_mode=change != "distance mode")
    assert judge(t, GRASPING, view).possible


def test_what_the_only_live_robot_gave_up_on_is_impossible_without_a_person() -> None:
    gave_up = {"pr2": frozenset({"PLACE-cup"})}
    alone = TableView(poses(), frozenset({"pr2"}), gave_up=gave_up)
    verdict = judge(tree(), SCENARIO, alone)
    assert not verdict.possible and "cup is beyond every live robot (pr2 gave up on it)" in verdict.message()
    assert judge(tree(), SCENARIO, TableView(poses(), ROBOTS, gave_up=gave_up)).possible  # baxter may do it
    assert judge(tree(), SCENARIO, TableView(poses(), frozenset({"pr2"}), gave_up=gave_up, people=True)).possible


def test_one_robot_gave_up_and_the_other_has_no_grasp() -> None:
    view = TableView(poses(GRASPING), ROBOTS, zeroed({"baxter": ZEROED_SIM_S}, "cup"),
                     gave_up={"pr2": frozenset({"PLACE-cup"})}, grasp_mode=True)
    verdict = judge(tree(), GRASPING, view)
    assert not verdict.possible and "pr2 gave up on it" in verdict.message() and "baxter scored it" in verdict.message()


def test_an_object_at_its_goal_is_not_judged_zeroed() -> None:
    """Grasp modules do not score an object at its goal; its behavior is done by seeing it there."""
    gx, gy = GRASPING.objects["burger"].goal
    at = poses(GRASPING, burger=((gx, gy, rest_height(GRASPING, "burger")), UPRIGHT))
    view = TableView(at, ROBOTS, zeroed({"pr2": 60.0, "baxter": 60.0}), grasp_mode=True)
    assert judge(tree(), GRASPING, view).possible


def test_zero_clock_counts_from_the_first_zero_frame_and_from_rest() -> None:
    clock = ZeroClock(threshold=20.0)
    objects = ["cup", "burger"]
    clock.observe("pr2", 1.0, {"cup": 50.0, "burger": 10.0}, objects)  # burger under threshold
    clock.observe("pr2", 3.0, {"cup": 50.0}, objects)  # burger unseen: 0
    clock.observe("pr2", 2.0, {"cup": 50.0, "burger": 90.0}, objects)  # an older frame, ignored
    assert clock.zeroed_for(["pr2", "baxter"], not_before=0.0) == {"pr2": {"burger": 2.0}}
    assert clock.zeroed_for(["pr2"], not_before=2.5) == {"pr2": {"burger": 0.5}}
    assert clock.zeroed_for(["pr2"], not_before=9.0) == {"pr2": {"burger": 0.0}}
    clock.observe("pr2", 4.0, {"cup": 50.0, "burger": 30.0}, objects)
    assert clock.zeroed_for(["pr2"], 0.0) == {"pr2": {}}
    clock.forget("pr2")
    assert clock.zeroed_for(["pr2"], 0.0) == {}


def test_stillness_is_reset_by_motion_and_work_not_by_jitter() -> None:
    still = Stillness()
    still.observe(1.0, {"cup": (0.0, 0.0, 0.7)})
    still.observe(2.0, {"cup": (0.002, 0.0, 0.7)})
    assert still.since == 1.0
    still.observe(3.0, {"cup": (0.02, 0.0, 0.7)})
    assert still.since == 3.0
    still.observe(4.0, {"cup": (0.02, 0.0, 0.7)}, busy=True)
    assert still.since == 4.0


def world(sim_time: float, seq: int, effectors: dict | None = None, **changed: Placed) -> WorldState:
    objects = {n: {"position": list(p.position), "orientation": list(p.orientation)}
               for n, p in poses(SCENARIO, **changed).items()}
    return WorldState.model_validate({"seq": seq, "sim_time": sim_time, "objects": objects,
                                      "effectors": effectors or {}})


def test_the_robot_gives_up_once_the_verdict_has_held() -> None:
    robot = RobotTeammate(SCENARIO, "pr2", Bus(BusConfig(), "feasible"))
    robot._on_world(world(1.0, 1, cup=off_table("cup")), "k")
    robot.check_possible()
    robot._on_world(world(1.0 + IMPOSSIBLE_HOLD_SIM_S / 2, 2), "k")  # it was put back: the clock restarts
    robot.check_possible()
    robot._on_world(world(2.0, 3, cup=off_table("cup")), "k")
    robot.check_possible()
    robot._on_world(world(2.0 + IMPOSSIBLE_HOLD_SIM_S, 4, cup=off_table("cup")), "k")
    with pytest.raises(TaskImpossible, match=r"at 3\.0 s simulated: cup fell off the table"):
        robot.check_possible()


def test_an_object_already_at_its_goal_stays_worth_choosing_with_the_grasp_score() -> None:
    """Its grasp module does not score it there; were its potential 0 the robot would never find it placed and the
    team would wait for nothing (a teammate killed just after putting it down)."""
    robot = RobotTeammate(GRASPING, "pr2", Bus(BusConfig(), "feasible"))
    gx, gy = GRASPING.objects["burger"].goal
    arm = {"pr2": {"pose": {"position": (0.0, -0.3, 0.9)}}}
    robot._on_world(world(1.0, 1, arm, burger=((gx, gy, rest_height(GRASPING, "burger")), UPRIGHT)), "k")
    potentials = robot.potentials()
    assert potentials["PLACE-burger"] > 0 and potentials["PLACE-cup"] == 0, potentials
