"""The robot's simulated copy of a person's task tree: transitions from observation, the since-times that tell
case (b) from case (c), claim answers as a robot peer gives them, OR conflicts, done from placement, changes."""

from __future__ import annotations

import pytest

from agents.human_model import HumanModel, node_for_object
from agents.tree import AndNode, OrNode, TaskTree, ThenNode, place
from scenarios.schema import load_scenario, resolve

pytestmark = pytest.mark.timeout(10)


def serve() -> TaskTree:
    """The paper's human-robot task: THEN(AND(burger, cup), AND(teapot, sugar))."""
    return TaskTree.from_spec(load_scenario(resolve("human-robot")).task)


def drinks() -> TaskTree:
    """AND(PLACE-plate, OR(PLACE-tea, THEN(PLACE-milk, PLACE-coffee)))."""
    latte = ThenNode("latte", place("milk"), place("coffee"))
    return TaskTree(AndNode("root", place("plate"), OrNode("drink", place("tea"), latte)))


def test_intent_makes_the_node_working_and_a_new_one_releases_it() -> None:
    m = HumanModel("ann", serve())
    assert m.working_on() is None and m.state_of("PLACE-cup") == "inactive"
    assert m.on_intent("PLACE-cup", 1.0)
    assert m.working_on() == "PLACE-cup" and m.state_of("PLACE-cup") == "working"
    assert m.tree.behaviors["PLACE-cup"].working_by == "ann" and not m.tree.is_eligible("PLACE-cup")
    assert not m.on_intent("PLACE-cup", 1.5)  # the same intent again: no change, since-time kept
    assert m.active_since("PLACE-cup") == 1.0
    assert m.on_intent("PLACE-burger", 2.0)  # changed their mind
    assert m.state_of("PLACE-cup") == "inactive" and m.tree.is_eligible("PLACE-cup")
    assert m.working_on() == "PLACE-burger" and m.active_since("PLACE-burger") == 2.0
    assert m.active_since("PLACE-cup") is None


def test_idle_releases_and_placement_is_done() -> None:
    m = HumanModel("ann", serve())
    m.on_intent("PLACE-burger", 0.5)
    assert m.on_idle() == "PLACE-burger"
    assert m.working_on() is None and m.state_of("PLACE-burger") == "inactive"
    assert m.on_idle() is None
    m.on_intent("PLACE-burger", 3.0)
    assert m.on_object_placed("PLACE-burger")
    assert m.state_of("PLACE-burger") == "done" and m.tree.behaviors["PLACE-burger"].done_by == "ann"
    assert m.working_on() is None and m.active_since("PLACE-burger") is None
    assert not m.on_intent("PLACE-burger", 4.0)  # reaching for a placed object again changes nothing
    assert not m.on_object_placed("PLACE-burger")
    assert m.on_object_placed("PLACE-cup", by="pr2")  # a robot's placement, seen too
    assert m.tree.behaviors["PLACE-cup"].done_by == "pr2"
    assert m.tree.eligible() == ["PLACE-teapot", "PLACE-sugar"]  # the THEN moved on in the model


def test_placing_a_node_other_than_the_current_keeps_the_intent() -> None:
    m = HumanModel("ann", serve())
    m.on_intent("PLACE-cup", 1.0)
    m.on_object_placed("PLACE-burger", by="baxter")
    assert m.working_on() == "PLACE-cup" and m.active_since("PLACE-cup") == 1.0


def test_active_since_tells_case_b_from_case_c() -> None:
    """(b) the person's node was active before the robot's check began: concede. (c) it turned active after."""
    m = HumanModel("ann", serve())
    m.on_intent("PLACE-cup", 10.0)
    check_started = 10.4
    since = m.active_since("PLACE-cup")
    assert since is not None and since <= check_started  # case (b)
    m.on_idle()
    check_started = 11.0
    m.on_intent("PLACE-cup", 11.3)
    since = m.active_since("PLACE-cup")
    assert since is not None and since > check_started  # case (c): conflict after the robot started -> dialog


def test_answer_claim_like_a_robot_peer() -> None:
    m = HumanModel("ann", serve())
    assert m.answer_claim("PLACE-cup") == (True, "free")
    m.on_intent("PLACE-cup", 1.0)
    assert m.answer_claim("PLACE-cup") == (False, "working")
    assert m.answer_claim("PLACE-burger") == (True, "free")
    m.on_object_placed("PLACE-cup")
    assert m.answer_claim("PLACE-cup") == (False, "done")
    with pytest.raises(KeyError):
        m.answer_claim("first")


def test_or_alternative_is_excluded() -> None:
    m = HumanModel("bob", drinks())
    m.on_intent("PLACE-milk", 1.0)  # starting the latte excludes the tea
    assert m.answer_claim("PLACE-tea") == (False, "excluded")
    assert m.answer_claim("PLACE-coffee") == (True, "free")  # same alternative: not excluded (THEN order is the tree's)
    assert m.answer_claim("PLACE-plate") == (True, "free")
    m.on_object_placed("PLACE-milk")
    assert m.answer_claim("PLACE-tea") == (False, "excluded")  # the done alternative still excludes it
    m2 = HumanModel("bob", drinks())
    m2.on_intent("PLACE-tea", 0.0)
    assert m2.answer_claim("PLACE-milk") == (False, "excluded")
    assert m2.answer_claim("PLACE-coffee") == (False, "excluded")
    m2.on_idle()
    assert m2.answer_claim("PLACE-milk") == (True, "free")


def test_a_robots_work_in_the_model_does_not_deny() -> None:
    """The model speaks for the person only: another teammate's work recorded in it is not the person's."""
    m = HumanModel("ann", serve())
    m.tree.set_working("PLACE-cup", "pr2")
    assert m.answer_claim("PLACE-cup") == (True, "free")
    m.on_intent("PLACE-cup", 2.0)  # the person goes for it anyway: recorded, so the robot sees the clash
    assert m.answer_claim("PLACE-cup") == (False, "working") and m.tree.behaviors["PLACE-cup"].working_by == "ann"


def test_node_for_object() -> None:
    t = serve()
    assert node_for_object(t, "cup") == "PLACE-cup"
    assert node_for_object(t, "teapot") == "PLACE-teapot"  # not yet eligible, still the person's goal
    assert node_for_object(t, "spoon") is None
    t.set_done("PLACE-cup", "ann")
    assert node_for_object(t, "cup") is None
    m = HumanModel("ann", serve())
    assert m.on_object_intent("sugar", 1.0) == "PLACE-sugar" and m.working_on() == "PLACE-sugar"
    assert m.on_object_intent("sugar", 2.0) == "PLACE-sugar" and m.active_since("PLACE-sugar") == 1.0


def test_changes_report_each_state_change_once() -> None:
    m = HumanModel("ann", serve())
    assert m.changes() == {}
    m.on_intent("PLACE-cup", 1.0)
    assert m.changes() == {"PLACE-cup": "working"}
    assert m.changes() == {}
    m.on_intent("PLACE-burger", 2.0)
    assert m.changes() == {"PLACE-burger": "working", "PLACE-cup": "inactive"}
    m.on_object_placed("PLACE-burger")
    m.on_intent("PLACE-burger", 3.0)
    assert m.changes() == {"PLACE-burger": "done"}
    m.on_idle()
    assert m.changes() == {}
