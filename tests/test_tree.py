"""Unit tests of the task tree's semantics: activation spreading, eligibility, done, lowering, conflicts."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.tree import AndNode, BehaviorNode, OrNode, TaskTree, ThenNode, place
from scenarios.schema import load_scenario

pytestmark = pytest.mark.timeout(60)

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "multi-robot-1.yaml"


def ones(tree: TaskTree, value: float = 1.0) -> dict[str, float]:
    return {n: value for n in tree.behaviors}


def run_to_completion(
    tree: TaskTree, potentials: dict[str, float], agent: str = "r1", limit: int = 10_000,
) -> list[str]:
    order: list[str] = []
    for _ in range(limit):
        if tree.complete:
            return order
        b = tree.update(potentials)
        assert b is not None, f"nothing selected before completion; eligible={tree.eligible()}"
        tree.set_working(b, agent)
        tree.set_done(b, agent)
        order.append(b)
    raise AssertionError("did not complete")


# ---------------------------------------------------------------------- building
def test_builder_and_from_spec_agree() -> None:
    spec_tree = TaskTree.from_spec(load_scenario(SCENARIO).task)
    built = TaskTree(
        AndNode(
            "set-table",
            ThenNode("tea", place("cup"), AndNode("sweeten", place("sugar"), place("teapot"))),
            ThenNode("food", place("sandwich"), OrNode("fruit", place("orange"), place("apple")), place("burger")),
        )
    )
    assert list(spec_tree.nodes) == list(built.nodes)
    assert [type(n) for n in spec_tree.nodes.values()] == [type(n) for n in built.nodes.values()]
    assert list(spec_tree.behaviors) == [
        "PLACE-cup", "PLACE-sugar", "PLACE-teapot", "PLACE-sandwich", "PLACE-orange", "PLACE-apple", "PLACE-burger",
    ]
    assert spec_tree.behaviors["PLACE-cup"].object == "cup"
    assert spec_tree.nodes["PLACE-cup"].parent is spec_tree.nodes["tea"]
    assert spec_tree.root.parent is None


def test_builder_rejects_bad_trees() -> None:
    with pytest.raises(ValueError, match="duplicate"):
        TaskTree(AndNode("a", place("x"), place("x")))
    with pytest.raises(ValueError, match="at least one child"):
        ThenNode("empty")
    shared = place("y")
    TaskTree(AndNode("a", shared))
    with pytest.raises(ValueError, match="already belongs"):
        TaskTree(AndNode("b", shared))


def test_state_is_read_only_outside_the_tree() -> None:
    tree = TaskTree(AndNode("a", place("x")))
    b = tree.behaviors["PLACE-x"]
    with pytest.raises(AttributeError):
        b.done = True  # type: ignore[misc]  # the test: read-only views refuse assignment
    with pytest.raises(AttributeError):
        b.working_by = "r1"  # type: ignore[misc]  # as above


def test_unknown_or_goal_names_are_key_errors() -> None:
    tree = TaskTree(AndNode("a", place("x")))
    with pytest.raises(KeyError, match="goal node"):
        tree.set_working("a", "r1")
    with pytest.raises(KeyError, match="not in the task tree"):
        tree.set_done("nope", "r1")


# ---------------------------------------------------------------------- THEN
def test_then_runs_strictly_in_order() -> None:
    tree = TaskTree(ThenNode("t", place("a"), place("b"), place("c")))
    pot = {"PLACE-a": 0.1, "PLACE-b": 5.0, "PLACE-c": 9.0}
    assert tree.eligible() == ["PLACE-a"]
    assert tree.update(pot) == "PLACE-a"
    tree.set_working("PLACE-a", "r1")
    assert tree.eligible() == []
    assert tree.update(pot) is None
    tree.set_done("PLACE-a", "r1")
    assert tree.eligible() == ["PLACE-b"]
    assert run_to_completion(tree, pot) == ["PLACE-b", "PLACE-c"]


def test_then_levels_go_to_first_unfinished_child_only() -> None:
    tree = TaskTree(ThenNode("t", place("a"), place("b")))
    tree.update(ones(tree))
    assert tree.nodes["PLACE-a"].activation_level == 1.0
    assert tree.nodes["PLACE-b"].activation_level == 0.0
    tree.set_working("PLACE-a", "r1")
    tree.update(ones(tree))
    assert tree.nodes["PLACE-a"].activation_level == 1.0, "a working behavior keeps its activation"
    assert tree.nodes["PLACE-a"].activation_potential == 0.0
    assert tree.root.activation_potential == 0.0


# ---------------------------------------------------------------------- AND
def test_and_any_order_and_several_at_once_for_different_agents() -> None:
    tree = TaskTree(AndNode("and", place("a"), place("b"), place("c")))
    assert tree.eligible() == ["PLACE-a", "PLACE-b", "PLACE-c"]
    assert tree.update({"PLACE-c": 3.0, "PLACE-a": 1.0, "PLACE-b": 2.0}) == "PLACE-c"
    tree.set_working("PLACE-c", "r1")
    assert tree.update({"PLACE-c": 3.0, "PLACE-a": 1.0, "PLACE-b": 2.0}) == "PLACE-b"
    tree.set_working("PLACE-b", "r2")
    assert tree.eligible() == ["PLACE-a"]
    tree.set_done("PLACE-b", "r2")
    tree.set_done("PLACE-c", "r1")
    assert not tree.complete
    assert tree.root.activation_level == 1.0
    tree.update(ones(tree))
    assert tree.nodes["PLACE-a"].activation_level == 1.0, "the only unfinished child gets the whole share"
    tree.set_done("PLACE-a", "r3")
    assert tree.complete
    assert {b.done_by for b in tree.behaviors.values()} == {"r1", "r2", "r3"}


def test_and_shares_are_relative_and_equal() -> None:
    tree = TaskTree(AndNode("and", place("a"), place("b"), place("c"), place("d")))
    tree.update(ones(tree))
    assert [b.activation_level for b in tree.behaviors.values()] == [0.25] * 4
    tree.set_done("PLACE-a", "r1")
    tree.update(ones(tree))
    assert [tree.nodes[n].activation_level for n in ("PLACE-b", "PLACE-c", "PLACE-d")] == pytest.approx([1 / 3] * 3)
    assert tree.nodes["PLACE-a"].activation_level == 0.0


@pytest.mark.parametrize("width", [10, 50, 500])
def test_wide_and_still_activates_every_child(width: int) -> None:
    tree = TaskTree(AndNode("wide", *(place(f"o{i}") for i in range(width))))
    assert len(tree.eligible()) == width
    pot = {f"PLACE-o{i}": 1.0 + (i == width - 1) for i in range(width)}
    assert tree.update(pot) == f"PLACE-o{width - 1}"
    assert all(b.activation_level == pytest.approx(1 / width) for b in tree.behaviors.values())
    assert len(run_to_completion(tree, pot)) == width


def test_nested_wide_ands_do_not_fall_under_a_threshold() -> None:
    inner = [AndNode(f"g{i}", *(place(f"o{i}-{j}") for j in range(30))) for i in range(30)]
    tree = TaskTree(AndNode("outer", *inner))
    assert len(tree.eligible()) == 900
    assert tree.update({"PLACE-o29-29": 0.5}) == "PLACE-o29-29"


def test_long_running_behavior_never_loses_activation() -> None:
    tree = TaskTree(AndNode("and", place("a"), place("b")))
    tree.update(ones(tree))
    tree.set_working("PLACE-a", "r1")
    for _ in range(10_000):
        tree.update(ones(tree))
    assert tree.nodes["PLACE-a"].activation_level == 0.5
    assert tree.behaviors["PLACE-a"].working_by == "r1"
    assert tree.update(ones(tree)) == "PLACE-b"


# ---------------------------------------------------------------------- OR
def test_or_one_alternative_excludes_the_others_and_reopens_on_release() -> None:
    tree = TaskTree(OrNode("or", place("a"), ThenNode("bc", place("b"), place("c")), place("d")))
    assert tree.eligible() == ["PLACE-a", "PLACE-b", "PLACE-d"]
    tree.update(ones(tree))
    assert [tree.nodes[n].activation_level for n in ("PLACE-a", "bc", "PLACE-d")] == [1.0, 1.0, 1.0]
    tree.set_working("PLACE-b", "r1")
    assert tree.eligible() == []
    assert not tree.is_eligible("PLACE-a") and not tree.is_eligible("PLACE-d")
    tree.clear_working("PLACE-b", "r1")
    assert tree.eligible() == ["PLACE-a", "PLACE-b", "PLACE-d"], "a released alternative opens the others again"
    tree.set_working("PLACE-b", "r1")
    tree.set_done("PLACE-b", "r1")
    assert tree.eligible() == ["PLACE-c"], "a partly done alternative still excludes the others"
    tree.update(ones(tree))
    assert tree.nodes["PLACE-a"].activation_level == 0.0
    tree.set_done("PLACE-c", "r1")
    assert tree.complete
    assert tree.eligible() == []
    assert tree.update(ones(tree)) is None


def test_or_done_when_one_alternative_done() -> None:
    tree = TaskTree(ThenNode("t", OrNode("or", place("a"), place("b")), place("c")))
    assert tree.eligible() == ["PLACE-a", "PLACE-b"]
    tree.set_done("PLACE-b", "r2")
    assert tree.nodes["or"].done
    assert tree.eligible() == ["PLACE-c"]


def test_or_potential_follows_the_started_alternative() -> None:
    tree = TaskTree(OrNode("or", ThenNode("x", place("a"), place("b")), place("c")))
    pot = {"PLACE-a": 1.0, "PLACE-b": 2.0, "PLACE-c": 7.0}
    assert tree.update(pot) == "PLACE-c"
    assert tree.root.activation_potential == 7.0
    tree.set_working("PLACE-a", "r2")
    tree.set_done("PLACE-a", "r2")
    assert tree.update(pot) == "PLACE-b"
    assert tree.root.activation_potential == 2.0
    assert tree.nodes["PLACE-c"].activation_potential == 0.0


def test_conflicts_are_or_alternatives_only() -> None:
    tree = TaskTree.from_spec(load_scenario(SCENARIO).task)
    assert tree.conflicts("PLACE-orange", "PLACE-apple")
    assert tree.conflicts("PLACE-apple", "PLACE-apple")
    assert not tree.conflicts("PLACE-orange", "PLACE-burger")
    assert not tree.conflicts("PLACE-sugar", "PLACE-teapot")
    assert tree.conflicting("PLACE-orange") == ["PLACE-apple"]
    assert tree.conflicting("PLACE-cup") == []
    nested = TaskTree(OrNode("o", ThenNode("t", place("a"), OrNode("o2", place("b"), place("c"))), place("d")))
    assert nested.conflicting("PLACE-b") == ["PLACE-c", "PLACE-d"]
    assert nested.conflicting("PLACE-d") == ["PLACE-a", "PLACE-b", "PLACE-c"]
    assert not nested.conflicts("PLACE-a", "PLACE-b")


# ---------------------------------------------------------------------- done, reopen, working
def test_done_propagates_upward() -> None:
    tree = TaskTree.from_spec(load_scenario(SCENARIO).task)
    for n in ("PLACE-cup", "PLACE-sugar"):
        tree.set_done(n, "r1")
    assert not tree.nodes["sweeten"].done and not tree.nodes["tea"].done
    tree.set_done("PLACE-teapot", "r2")
    assert tree.nodes["sweeten"].done and tree.nodes["tea"].done and not tree.root.done
    tree.set_done("PLACE-sandwich", "r1")
    tree.set_done("PLACE-apple", "r2")
    assert tree.nodes["fruit"].done
    assert not tree.nodes["PLACE-orange"].done
    tree.set_done("PLACE-burger", "r1")
    assert tree.complete


def test_set_done_is_idempotent_and_keeps_the_first_doer() -> None:
    tree = TaskTree(AndNode("a", place("x"), place("y")))
    assert tree.set_done("PLACE-x", "r1")
    assert not tree.set_done("PLACE-x", "r2")
    assert tree.behaviors["PLACE-x"].done_by == "r1"
    assert not tree.set_working("PLACE-x", "r2"), "a done behavior cannot be worked on"
    assert tree.behaviors["PLACE-x"].working_by is None


def test_reopen_recomputes_goal_done_flags() -> None:
    tree = TaskTree(ThenNode("t", AndNode("a", place("x"), place("y")), place("z")))
    for n in ("PLACE-x", "PLACE-y", "PLACE-z"):
        tree.set_done(n, "r1")
    assert tree.complete
    assert tree.reopen("PLACE-x")
    assert not tree.behaviors["PLACE-x"].done and tree.behaviors["PLACE-x"].done_by is None
    assert not tree.nodes["a"].done and not tree.complete
    assert tree.eligible() == ["PLACE-x"]
    assert not tree.reopen("PLACE-x")
    assert tree.update(ones(tree)) == "PLACE-x"


def test_reopen_in_or_alternative_opens_others_again() -> None:
    tree = TaskTree(OrNode("o", place("a"), place("b")))
    tree.set_done("PLACE-a", "r1")
    assert tree.complete and tree.eligible() == []
    tree.reopen("PLACE-a")
    assert tree.eligible() == ["PLACE-a", "PLACE-b"]


def test_clear_working_only_by_the_worker() -> None:
    tree = TaskTree(AndNode("a", place("x")))
    tree.set_working("PLACE-x", "r1")
    assert not tree.clear_working("PLACE-x", "r2")
    assert tree.behaviors["PLACE-x"].working_by == "r1"
    assert tree.clear_working("PLACE-x", "r1")
    assert tree.is_eligible("PLACE-x")
    tree.set_working("PLACE-x", "r2")
    assert tree.clear_agent("r2") == ["PLACE-x"]
    assert tree.is_eligible("PLACE-x")


# ---------------------------------------------------------------------- selection and state
def test_selection_ties_go_to_tree_order_and_zero_is_never_selected() -> None:
    tree = TaskTree(AndNode("a", place("x"), place("y"), place("z")))
    assert tree.update({"PLACE-x": 1.0, "PLACE-y": 2.0, "PLACE-z": 2.0}) == "PLACE-y"
    assert tree.update({}) is None
    assert tree.update({"PLACE-x": 0.0, "PLACE-y": -1.0, "PLACE-z": float("nan")}) is None
    assert tree.root.activation_potential == 0.0


def test_only_eligible_behaviors_are_returned() -> None:
    tree = TaskTree(ThenNode("t", place("a"), place("b")))
    assert tree.update({"PLACE-b": 100.0}) is None
    assert tree.nodes["PLACE-b"].activation_potential == 0.0


def test_active_flag_follows_the_selection_and_state_of() -> None:
    tree = TaskTree(AndNode("a", place("x"), place("y")))
    pot = {"PLACE-x": 2.0, "PLACE-y": 1.0}
    assert tree.update(pot) == "PLACE-x"
    assert tree.behaviors["PLACE-x"].active and not tree.behaviors["PLACE-y"].active
    assert tree.state_of("PLACE-x", "r1") == "active"
    assert tree.state_of("PLACE-y", "r1") == "inactive"
    tree.set_working("PLACE-x", "r1")
    assert tree.state_of("PLACE-x", "r1") == "working"
    assert tree.state_of("PLACE-x", "r2") == "inactive"
    assert tree.update(pot) == "PLACE-y"
    assert not tree.behaviors["PLACE-x"].active and tree.behaviors["PLACE-y"].active
    tree.set_working("PLACE-y", "r2")
    assert tree.state_of("PLACE-y", "r1") == "inactive", "a peer took it: no longer my selection"
    tree.set_done("PLACE-x", "r1")
    assert tree.state_of("PLACE-x", "r2") == "done"
    assert tree.state_of("a", "r1") == "inactive"


# ---------------------------------------------------------------------- lowering
def test_lower_activation_suppresses_for_n_cycles_then_restores() -> None:
    tree = TaskTree(AndNode("a", place("x"), place("y")))
    pot = {"PLACE-x": 2.0, "PLACE-y": 1.0}
    assert tree.update(pot) == "PLACE-x"
    tree.lower_activation("PLACE-x", cycles=3)
    assert not tree.is_eligible("PLACE-x")
    assert tree.state_of("PLACE-x", "r1") == "inactive"
    assert tree.lowered() == {"PLACE-x": 3}
    picks = [tree.update(pot) for _ in range(3)]
    assert picks == ["PLACE-y"] * 3
    assert tree.nodes["PLACE-x"].activation_level == 0.0
    assert tree.is_eligible("PLACE-x")
    assert tree.update(pot) == "PLACE-x"
    assert tree.lowered() == {}


def test_lower_activation_of_a_goal_suppresses_its_subtree_and_can_be_lifted() -> None:
    tree = TaskTree(AndNode("a", ThenNode("t", place("x")), place("y")))
    tree.lower_activation("t", cycles=100)
    assert tree.eligible() == ["PLACE-y"]
    assert tree.update({"PLACE-x": 5.0}) is None
    tree.lower_activation("t", cycles=0)
    assert tree.eligible() == ["PLACE-x", "PLACE-y"]


def test_lowering_everything_stalls_then_resumes() -> None:
    tree = TaskTree(AndNode("a", place("x"), place("y")))
    tree.lower_activation("PLACE-x", 2)
    tree.lower_activation("PLACE-y", 5)
    assert [tree.update(ones(tree)) for _ in range(6)] == [None, None, "PLACE-x", "PLACE-x", "PLACE-x", "PLACE-x"]


# ---------------------------------------------------------------------- the scenario
def test_multi_robot_scenario_two_teammates() -> None:
    scenario = load_scenario(SCENARIO)
    trees = {name: TaskTree.from_spec(scenario.task) for name in ("pr2", "baxter")}
    pot = {
        "pr2": {"PLACE-cup": 3.0, "PLACE-sandwich": 4.0, "PLACE-orange": 5.0, "PLACE-apple": 1.0, "PLACE-sugar": 2.0,
                "PLACE-teapot": 1.0, "PLACE-burger": 2.0},
        "baxter": {"PLACE-cup": 4.0, "PLACE-sandwich": 1.0, "PLACE-orange": 1.0, "PLACE-apple": 6.0, "PLACE-sugar": 1.0,
                   "PLACE-teapot": 3.0, "PLACE-burger": 2.0},
    }

    def everyone(op: str, node: str, agent: str) -> None:
        for t in trees.values():
            getattr(t, op)(node, agent)

    assert trees["pr2"].update(pot["pr2"]) == "PLACE-sandwich"
    everyone("set_working", "PLACE-sandwich", "pr2")
    assert trees["baxter"].update(pot["baxter"]) == "PLACE-cup"
    everyone("set_working", "PLACE-cup", "baxter")
    assert trees["pr2"].update(pot["pr2"]) is None
    everyone("set_done", "PLACE-sandwich", "pr2")
    assert trees["pr2"].eligible() == ["PLACE-orange", "PLACE-apple"]
    assert trees["pr2"].update(pot["pr2"]) == "PLACE-orange"
    everyone("set_working", "PLACE-orange", "pr2")
    assert "PLACE-apple" not in trees["baxter"].eligible()
    everyone("set_done", "PLACE-cup", "baxter")
    assert trees["baxter"].update(pot["baxter"]) == "PLACE-teapot"
    everyone("set_working", "PLACE-teapot", "baxter")
    everyone("set_done", "PLACE-orange", "pr2")
    assert trees["pr2"].update(pot["pr2"]) == "PLACE-sugar"
    everyone("set_working", "PLACE-sugar", "pr2")
    assert trees["pr2"].eligible() == ["PLACE-burger"]
    everyone("set_done", "PLACE-teapot", "baxter")
    assert trees["baxter"].update(pot["baxter"]) == "PLACE-burger"
    everyone("set_working", "PLACE-burger", "baxter")
    everyone("set_done", "PLACE-sugar", "pr2")
    everyone("set_done", "PLACE-burger", "baxter")
    for t in trees.values():
        assert t.complete
        assert not t.behaviors["PLACE-apple"].done
        assert t.nodes["fruit"].done


def test_single_teammate_completes_the_scenario_in_a_valid_order() -> None:
    tree = TaskTree.from_spec(load_scenario(SCENARIO).task)
    order = run_to_completion(tree, ones(tree))
    assert order.index("PLACE-cup") < order.index("PLACE-sugar")
    assert order.index("PLACE-cup") < order.index("PLACE-teapot")
    assert order.index("PLACE-sandwich") < order.index("PLACE-orange") < order.index("PLACE-burger")
    assert "PLACE-apple" not in order
    assert len(order) == 6


def test_behavior_node_alone_is_a_tree() -> None:
    tree = TaskTree(BehaviorNode("only", "thing"))
    assert tree.update({"only": 1.0}) == "only"
    tree.set_done("only", "r1")
    assert tree.complete


def test_behavior_states_agree_with_state_of_through_a_run() -> None:
    import random

    rng = random.Random(3)
    tree = TaskTree(ThenNode("root", AndNode("g", place("a"), place("b"), OrNode("o", place("x"), place("y"))),
                             place("z")))
    seen: set[str] = set()
    for _ in range(60):
        choice = tree.update({b: rng.random() for b in tree.behaviors})
        step = rng.random()
        if choice is not None and step < 0.3:
            tree.set_working(choice, rng.choice(["me", "peer"]))
        elif step < 0.5 and (working := [n for n, b in tree.behaviors.items() if b.working_by and not b.done]):
            n = rng.choice(working)
            (tree.set_done if rng.random() < 0.7 else tree.clear_working)(n, tree.behaviors[n].working_by or "")
        elif choice is not None and step < 0.6:
            tree.lower_activation(choice, rng.randint(1, 5))
        states = [(n, s) for n, _, s in tree.behavior_states("me")]
        assert states == [(n, tree.state_of(n, "me")) for n in tree.behaviors]
        seen.update(s for _, s in states)
    assert seen == {"done", "working", "active", "inactive"}, "every state met"
