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

from agents.human_model import HumanModel
from agents.tree import TaskTree
from bus.messages import WorldState
from perception.intent import IntentEstimate, IntentTracker, noisy
from scenarios.goals import at_goal, lifted
from scenarios.schema import Scenario
from world.geometry import half_height

STILL = 0.002
HAND_ON = 0.04
# The pseudo-object standing for a person's seat (at hand height above the table edge they sit at): as wide as
# their side of the table, so a hand heading home past an object on the way is withdrawing, not reaching for it.
WITHDRAW = "withdraw:"
SEAT_HEIGHT = 0.12
SEAT_DEPTH, SEAT_WIDTH = 0.15, 0.35


@dataclass(frozen=True)
class Observation:
    """What changed in one person's model after one world state."""

    human: str
    intent: str | None = None
    node: str | None = None
    confidence: float = 0.0
    placed: tuple[str, ...] = ()


def _seat_half(yaw_deg: float) -> np.ndarray:
    """Half-sizes (x, y, z) of a seat region facing ``yaw_deg``: shallow along the facing direction, wide across it."""
    yaw = math.radians(yaw_deg)
    along_x = abs(math.cos(yaw)) >= abs(math.sin(yaw))
    return np.array([SEAT_DEPTH, SEAT_WIDTH, 0.1] if along_x else [SEAT_WIDTH, SEAT_DEPTH, 0.1])


class PersonWatch:
    """One robot's view of every person at the table."""

    def __init__(self, scenario: Scenario, seed: int = 0) -> None:
        self.scenario = scenario
        self.rng = np.random.default_rng(seed)
        self.noise = scenario.intent.observation_noise
        self.trackers = {h.name: IntentTracker(scenario.intent) for h in scenario.humans}
        self.models = {h.name: HumanModel(h.name, TaskTree.from_spec(scenario.task)) for h in scenario.humans}
        self._intent: dict[str, str | None] = {h.name: None for h in scenario.humans}
        self._last: dict[str, tuple[float, float, float]] = {}
        self._fed: dict[str, float] = {}
        self._est: dict[str, IntentEstimate | None] = {}
        top = scenario.world.table_top + SEAT_HEIGHT
        self.seat = {h.name: np.array([h.base[0], h.base[1], top]) for h in scenario.humans}
        self.half_size = {name: np.asarray(spec.size, dtype=float) / 2 for name, spec in scenario.objects.items()}
        self.seat_half = {h.name: _seat_half(h.base[2]) for h in scenario.humans}

    def at_goal(self, world: WorldState, obj: str) -> bool:
        """The object stands still at its goal, upright on the table, and no hand is on it (a person let go)."""
        pose = world.objects.get(obj)
        if pose is None:
            return False
        before = self._last.get(obj)
        self._last[obj] = pose.position
        still = before is not None and math.dist(before, pose.position) < STILL
        free = not any(self._at_hand(h.position, obj, pose.position) for h in world.hands.values())
        return still and free and at_goal(self.scenario, obj, pose.position, pose.orientation, z_tol=0.01)

    def _at_hand(self, hand: tuple[float, float, float], obj: str, position: tuple[float, float, float]) -> bool:
        """Whether ``obj`` at ``position`` is within reach of the fingers of the hand at ``hand``."""
        return math.dist(hand, position) <= half_height(self.scenario.objects[obj]) + HAND_ON

    def _carried_by_another(self, world: WorldState, obj: str, hand: tuple[float, float, float]) -> bool:
        position = world.objects[obj].position
        return lifted(self.scenario, obj, position[2]) and not self._at_hand(hand, obj, position)

    def observe(self, world: WorldState, robot_working: set[str]) -> list[Observation]:
        """Fold one world state into every person's model; returns what changed."""
        out: list[Observation] = []
        names = list(self.scenario.objects)
        positions = np.array([world.objects[n].position for n in names if n in world.objects])
        names = [n for n in names if n in world.objects]
        settled = {n for n in names if self.at_goal(world, n)}
        for human in self.trackers:
            model = self.models[human]
            placed = tuple(
                node for node, b in model.tree.behaviors.items()
                if not b.done and node not in robot_working and b.object in settled
            )
            for done in placed:
                model.on_object_placed(done, human)
            hand = world.hands.get(human)
            if hand is None:
                if placed:
                    out.append(Observation(human, placed=placed))
                continue
            # a person goes for objects the task still needs: placed ones are no candidates, nor one up in
            # another's hand (a person waits for a robot to let go; a carried object crossing the reach would
            # otherwise look approached)
            unfinished = {b.object for b in model.tree.behaviors.values() if not b.done}
            carried = {n for n in names if self._carried_by_another(world, n, hand.position)}
            keep = [i for i, n in enumerate(names) if n in unfinished and n not in carried]
            # the person's own seat is a candidate too: a hand heading back there is withdrawing, not reaching
            est = self._track(human, world, [*(names[i] for i in keep), WITHDRAW],
                              np.vstack([positions[keep].reshape(-1, 3), self.seat[human]]))
            obj = est.object if est is not None and est.object != WITHDRAW else None
            node: str | None = None
            if obj is not None and obj != self._intent[human]:
                node = model.on_object_intent(obj, world.sim_time)
            elif obj is None and self._intent[human] is not None:
                model.on_idle()
            self._intent[human] = obj
            if node is not None or placed:
                out.append(Observation(human, obj if node else None, node, est.confidence if est else 0.0, placed))
        return out

    def _track(self, human: str, world: WorldState, names: list[str], positions: np.ndarray) -> IntentEstimate | None:
        """Feed the tracker every hand sample it has not seen yet (the world repeats its last few in each state)."""
        last = self._fed.get(human, -math.inf)
        samples = [(s.t, s.position) for s in world.hand_track.get(human, ()) if s.t > last]
        if not samples and human not in world.hand_track and world.sim_time > last:
            samples = [(world.sim_time, world.hands[human].position)]
        extents = np.array([self.seat_half[human] if n == WITHDRAW else self.half_size.get(n, np.zeros(3))
                            for n in names]).reshape(-1, 3)
        for t, position in samples:
            seen = noisy(np.asarray(position, dtype=float), self.noise, self.rng)
            self._est[human] = self.trackers[human].observe(t, seen, (tuple(names), positions), extents)
            self._fed[human] = t
        return self._est.get(human)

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
