"""A robot's theory of mind: it watches each person's hand, recognises intent and keeps a model of their tree.

Thin glue between the world state and the pure parts (``IntentTracker``, ``HumanModel``): the hand is
observed with noise, the recognised intent becomes the person's working node in the model, an object seen
arriving at its goal with no robot on it marks the node done. Nothing here comes from the person's own
process: people publish no plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.human_model import HumanModel, node_for_object
from agents.tree import TaskTree
from bus.messages import WorldState
from perception.intent import IntentTracker, noisy
from scenarios.schema import Scenario

STILL = 0.002
HAND_ON = 0.04


@dataclass(frozen=True)
class Observation:
    """What changed in one person's model after one world state."""

    human: str
    intent: str | None = None
    node: str | None = None
    confidence: float = 0.0
    placed: tuple[str, ...] = ()


class PersonWatch:
    """One robot's view of every person at the table."""

    def __init__(self, scenario: Scenario, seed: int = 0) -> None:
        self.scenario = scenario
        self.rng = np.random.default_rng(seed)
        self.noise = scenario.intent.observation_noise
        self.trackers = {h.name: IntentTracker(scenario.intent) for h in scenario.humans}
        self.models = {h.name: HumanModel(h.name, TaskTree.from_spec(scenario.task)) for h in scenario.humans}
        self.goal_of = {name: spec.goal for name, spec in scenario.objects.items()}
        self._intent: dict[str, str | None] = {h.name: None for h in scenario.humans}
        self._last: dict[str, tuple[float, float, float]] = {}

    def at_goal(self, world: WorldState, obj: str) -> bool:
        """The object stands still at its goal, upright on the table, and no hand is on it (a person let go)."""
        pose = world.objects.get(obj)
        if pose is None:
            return False
        gx, gy = self.goal_of[obj]
        spec = self.scenario.objects[obj]
        resting = abs(pose.position[2] - (self.scenario.world.table_top + spec.size[2] / 2)) < 0.01
        near = math.hypot(pose.position[0] - gx, pose.position[1] - gy) <= self.scenario.world.goal_tolerance
        before = self._last.get(obj)
        self._last[obj] = pose.position
        still = before is not None and math.dist(before, pose.position) < STILL
        free = all(math.dist(h.position, pose.position) > spec.size[2] / 2 + HAND_ON for h in world.hands.values())
        return resting and near and still and free

    def observe(self, world: WorldState, robot_working: set[str]) -> list[Observation]:
        """Fold one world state into every person's model; returns what changed."""
        out: list[Observation] = []
        names = list(self.scenario.objects)
        positions = np.array([world.objects[n].position for n in names if n in world.objects])
        names = [n for n in names if n in world.objects]
        settled = {n for n in names if self.at_goal(world, n)}
        for human, tracker in self.trackers.items():
            model = self.models[human]
            placed = tuple(
                node for node, b in model.tree.behaviors.items()
                if not b.done and node not in robot_working and b.object in settled
            )
            for node in placed:
                model.on_object_placed(node, human)
            hand = world.hands.get(human)
            if hand is None:
                if placed:
                    out.append(Observation(human, placed=placed))
                continue
            seen = noisy(np.asarray(hand.position, dtype=float), self.noise, self.rng)
            est = tracker.observe(world.sim_time, seen, (names, positions))
            obj = est.object if est is not None else None
            node = None
            if obj is not None and obj != self._intent[human]:
                node = model.on_object_intent(obj, world.sim_time)
            elif obj is None and self._intent[human] is not None:
                model.on_idle()
            self._intent[human] = obj
            if node is not None or placed:
                out.append(Observation(human, obj if node else None, node, est.confidence if est else 0.0, placed))
        return out

    def mark_done(self, node: str, by: str | None) -> None:
        """The robot's own tree learned that ``node`` is done: every person sees that too."""
        for model in self.models.values():
            if not model.tree.behaviors[node].done:
                model.on_object_placed(node, by)

    def person_on(self, node: str) -> tuple[str, float | None] | None:
        """(person, since when) if some person's model works on ``node`` or an OR alternative of it."""
        for human, model in self.models.items():
            granted, reason = model.answer_claim(node)
            if not granted and reason != "done":
                return human, model.active_since(node)
        return None
