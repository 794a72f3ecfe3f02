"""The simulated person's pure core: human-like hand paths, choices within the task's constraints, answers."""

from __future__ import annotations

import numpy as np
import pytest

from agents.human_policy import (
    Choice,
    answer,
    blocked,
    carry_path,
    choose,
    clearance_lift,
    min_jerk,
    reach_path,
    reaction_delay,
)
from agents.tree import TaskTree
from scenarios.schema import HumanPolicy, HumanStep, TaskNode

pytestmark = pytest.mark.timeout(30)

START = (0.6, 0.0, 0.745)
TARGET = (0.05, 0.18, 0.74)


def _tree() -> TaskTree:
    """The paper's task: THEN(AND(burger, cup), AND(teapot, sugar))."""
    place = lambda o: {"type": "PLACE", "object": o}  # noqa: E731
    spec = TaskNode.model_validate({"type": "THEN", "name": "serve", "children": [
        {"type": "AND", "name": "first", "children": [place("burger"), place("cup")]},
        {"type": "AND", "name": "then", "children": [place("teapot"), place("sugar")]},
    ]})
    return TaskTree.from_spec(spec)


def _speed(path: np.ndarray, duration: float) -> np.ndarray:
    dt = duration / (len(path) - 1)
    return np.linalg.norm(np.diff(path, axis=0), axis=1) / dt


def test_reach_is_bell_shaped_and_ends_at_the_target() -> None:
    path, duration = reach_path(START, TARGET, 0.5, 0.08, 0.1, np.random.default_rng(3))
    assert np.allclose(path[0], START) and np.allclose(path[-1], TARGET)
    v = _speed(path, duration)
    peak = int(np.argmax(v))
    assert 0.3 * len(v) < peak < 0.7 * len(v), "speed peaks mid-reach"
    assert v[0] < 0.1 * v[peak] and v[-1] < 0.1 * v[peak], "starts and ends at rest"
    smooth = np.convolve(v, np.ones(5) / 5, mode="valid")
    rising, falling = np.diff(smooth[: peak - 4]), np.diff(smooth[peak:])
    assert (rising > -0.02 * v[peak]).all() and (falling < 0.02 * v[peak]).all(), "one hump"
    length = float(np.linalg.norm(np.subtract(TARGET, START)))
    assert 0.8 * length / 0.5 < duration < 2.0 * length / 0.5


def test_reach_approaches_from_above_with_bounded_curvature() -> None:
    length = float(np.linalg.norm(np.subtract(TARGET, START)))
    chord = np.subtract(TARGET, START)[:2] / np.linalg.norm(np.subtract(TARGET, START)[:2])
    normal = np.array([-chord[1], chord[0]])
    sides = set()
    for seed in range(20):
        curvature = 0.1
        path, _ = reach_path(START, TARGET, 0.5, curvature, 0.1, np.random.default_rng(seed))
        lateral = (path[:, :2] - np.asarray(START[:2])) @ normal
        extreme = lateral[np.argmax(np.abs(lateral))]
        assert 0.7 * curvature * length < abs(extreme) < curvature * length + 0.01
        sides.add(np.sign(extreme))
        tail = path[-len(path) // 4:, 2]
        assert (tail >= TARGET[2] - 1e-3).all() and path[len(path) // 2, 2] > TARGET[2] + 0.04, "comes down from above"
    assert sides == {-1.0, 1.0}, "bulges to either side"
    straight, _ = reach_path(START, TARGET, 0.5, 0.0, 0.1, np.random.default_rng(0))
    assert np.abs((straight[:, :2] - np.asarray(START[:2])) @ normal).max() < 0.01


def test_paths_are_deterministic_per_seed_and_vary_across_seeds() -> None:
    a, da = reach_path(START, TARGET, 0.5, 0.08, 0.2, np.random.default_rng(7))
    b, db = reach_path(START, TARGET, 0.5, 0.08, 0.2, np.random.default_rng(7))
    c, dc = reach_path(START, TARGET, 0.5, 0.08, 0.2, np.random.default_rng(8))
    assert da == db and np.array_equal(a, b)
    assert da != dc or not np.array_equal(a, c)
    durations = [reach_path(START, TARGET, 0.5, 0.08, 0.2, np.random.default_rng(s))[1] for s in range(30)]
    assert np.std(durations) > 0.02


def test_carry_lifts_then_lowers_onto_the_goal() -> None:
    goal = (-0.32, 0.08, 0.70)
    path, duration = carry_path(TARGET, goal, 0.5, 0.08, 0.1, np.random.default_rng(1), lift=0.12)
    assert np.allclose(path[-1], goal)
    assert path[:, 2].max() > max(TARGET[2], goal[2]) + 0.1
    assert path[-2, 2] > path[-1, 2] - 1e-9
    v = _speed(path, duration)
    assert v[0] < 0.1 * v.max() and v[-1] < 0.1 * v.max()
    assert clearance_lift(0.7, 0.7, 0.755, 0.05, 0.06) == pytest.approx(0.135)
    assert clearance_lift(0.7, 0.7, 0.6, 0.05, 0.06) == 0.06


def test_min_jerk_and_reaction_time() -> None:
    tau = np.linspace(0, 1, 11)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0) and s[5] == pytest.approx(0.5)
    policy = HumanPolicy(reaction_s=0.8, reaction_sd=0.2)
    delays = [reaction_delay(policy, np.random.default_rng(i)) for i in range(200)]
    assert min(delays) >= 0 and 0.7 < float(np.mean(delays)) < 0.9


def pick(tree: TaskTree, policy: HumanPolicy, taken: set[str], rng: np.random.Generator, step: int = 0) -> Choice:
    """``choose``'s choice, which must be one."""
    c = choose(tree, policy, taken, rng, step=step)
    assert c is not None, "nothing chosen"
    return c


def test_choose_respects_then_order_and_working_robots() -> None:
    tree, rng = _tree(), np.random.default_rng(0)
    for _ in range(20):
        c = choose(tree, HumanPolicy(), set(), rng)
        assert c is not None and c.node in ("PLACE-burger", "PLACE-cup") and c.step is None
    assert blocked(tree, "PLACE-teapot") == "order"
    tree.set_working("PLACE-burger", "baxter")
    assert pick(tree, HumanPolicy(), set(), rng).node == "PLACE-cup"
    assert choose(tree, HumanPolicy(), {"PLACE-cup"}, rng) is None, "nothing left: wait"
    tree.set_done("PLACE-burger", "baxter")
    tree.set_done("PLACE-cup", "pr2")
    assert {pick(tree, HumanPolicy(), set(), rng).node for _ in range(20)} == {"PLACE-teapot", "PLACE-sugar"}


def test_choose_follows_preferences() -> None:
    tree, rng = _tree(), np.random.default_rng(0)
    policy = HumanPolicy(preferences=["sugar", "cup", "burger"])
    assert pick(tree, policy, set(), rng).node == "PLACE-cup", "sugar not yet allowed; next preference"
    tree.set_working("PLACE-cup", "pr2")
    assert pick(tree, policy, set(), rng).node == "PLACE-burger"


def test_choose_follows_the_script_first() -> None:
    tree, rng = _tree(), np.random.default_rng(0)
    policy = HumanPolicy(preferences=["burger"], script=[
        HumanStep(object="cup", answer="concede"), HumanStep(object="teapot", wait_s=1.5, answer="continue"),
    ])
    tree.set_working("PLACE-cup", "pr2")
    first = pick(tree, policy, set(), rng)
    assert (first.node, first.step) == ("PLACE-cup", 0), "scripted steps are deliberate, even against a robot"
    skipped = pick(tree, policy, {"PLACE-cup"}, rng)
    assert skipped.node == "PLACE-burger" and skipped.step is None, "teapot must wait for THEN; burger meanwhile"
    tree.set_working("PLACE-burger", "baxter")
    assert choose(tree, policy, {"PLACE-cup"}, rng, step=1) is None
    tree.set_done("PLACE-burger", "baxter")
    tree.set_done("PLACE-cup", "pr2")
    later = pick(tree, policy, set(), rng, step=1)
    assert (later.node, later.step, later.wait_s) == ("PLACE-teapot", 1, 1.5)
    tree.set_done("PLACE-teapot", "baxter")
    assert pick(tree, policy, set(), rng, step=1).node == "PLACE-sugar", "done step skipped, script exhausted"


def test_choose_skips_excluded_alternatives() -> None:
    spec = TaskNode.model_validate({"type": "OR", "name": "fruit", "children": [
        {"type": "PLACE", "object": "apple"}, {"type": "PLACE", "object": "orange"}]})
    tree = TaskTree.from_spec(spec)
    tree.set_working("PLACE-orange", "pr2")
    policy = HumanPolicy(script=[HumanStep(object="apple")])
    assert blocked(tree, "PLACE-apple") == "excluded"
    assert choose(tree, policy, set(), np.random.default_rng(0)) is None


def test_answers_follow_script_then_policy() -> None:
    rng = np.random.default_rng(0)
    step = HumanStep(object="cup", answer="concede")
    policy = HumanPolicy(answer="continue", script=[step, HumanStep(object="teapot")])
    assert answer(policy, step, rng) == "concede"
    assert answer(policy, "PLACE-cup", rng) == "concede"
    assert answer(policy, "teapot", rng) == "continue", "a step without its own answer uses the policy's"
    assert answer(policy, None, rng) == "continue"
    assert answer(HumanPolicy(answer="concede"), None, rng) == "concede"
    coin = HumanPolicy(answer="random")
    draws = [answer(coin, None, np.random.default_rng(s)) for s in range(40)]
    assert set(draws) == {"continue", "concede"}
    assert draws == [answer(coin, None, np.random.default_rng(s)) for s in range(40)]
