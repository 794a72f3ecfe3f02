"""A person played from the dashboard (``hrteam run --human NAME=web``, ``hrteam human NAME --web``).

The person's process stays the one that decides and acts, as in the terminal mode; only where its choices and
answers come from changes. It publishes a ``PersonPrompt`` (the behaviors the task allows the person now, the
robot's question waiting for an answer) on ``keys.person_prompt`` whenever that changes and once a second, and
takes ``PersonInput`` clicks from ``keys.person_input``: a chosen behavior becomes the person's next ``Choice``,
an answer becomes the person's decision, which ``Human._answer`` sends as the same ``DialogAnswer`` the terminal
mode sends.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Collection

from agents.human_policy import Choice, enabled
from agents.tree import TaskTree
from bus.messages import OpenQuestion, PersonInput, PersonPrompt, Question
from bus.session import Bus
from bus.vocabulary import Decision

log = logging.getLogger("hrteam.human")

REPUBLISH_WALL_S = 1.0  # a dashboard that opens late, or lost a prompt, has the person's prompt within this
POLL_WALL_S = 0.05  # how often the offer is checked against the tree while the person chooses


def options(tree: TaskTree, taken: Collection[str], robots: Collection[str]) -> tuple[list[str], dict[str, str]]:
    """The behaviors the task allows the person now, in tree order, and those among them a robot works on (by
    that robot): a person may still turn to a robot's behavior, which is how a robot comes to ask them. Not offered:
    what is done, excluded by a started OR alternative, waiting for a THEN predecessor, or recently left
    (``taken``)."""
    choices: list[str] = []
    contested: dict[str, str] = {}
    for name, b in tree.behaviors.items():
        if name in taken or not enabled(tree, name):
            continue
        if b.working_by is not None and b.working_by not in robots:
            continue
        choices.append(name)
        if b.working_by is not None:
            contested[name] = b.working_by
    return choices, contested


class WebPlayer:
    """The dashboard's side of one person: what it is offered, and the clicks it gets back."""

    def __init__(self, bus: Bus, name: str, dialog_timeout_s: float, sim_time: Callable[[], float]) -> None:
        self.bus = bus
        self.name = name
        self.dialog_timeout_s = dialog_timeout_s
        self.sim_time = sim_time
        self.inputs: asyncio.Queue[PersonInput] = asyncio.Queue()
        self.seq = 0
        self.choosing = False
        self.choices: list[str] = []
        self.contested: dict[str, str] = {}
        self.question: OpenQuestion | None = None
        self.doing: str | None = None
        self.note = ""
        self._beat: asyncio.Task | None = None

    def connect(self) -> None:
        self.bus.subscribe(self.bus.keys.person_input(self.name), PersonInput, self._on_input)
        self._beat = asyncio.ensure_future(self._heartbeat())

    def close(self) -> None:
        if self._beat is not None:
            self._beat.cancel()

    def _on_input(self, msg: PersonInput, _key: str) -> None:
        if msg.human == self.name:
            self.inputs.put_nowait(msg)

    async def _heartbeat(self) -> None:
        while True:
            self.publish()
            await asyncio.sleep(REPUBLISH_WALL_S)

    def publish(self) -> None:
        self.seq += 1
        self.bus.publish(self.bus.keys.person_prompt(self.name), PersonPrompt(
            human=self.name, seq=self.seq, wall_time=time.time(), sim_time=self.sim_time(), choosing=self.choosing,
            choices=self.choices if self.choosing else [], contested=self.contested if self.choosing else {},
            question=self.question, doing=self.doing, note=self.note[:200],
        ))

    def say(self, text: str) -> None:
        """A line of news for the person (what the terminal mode prints)."""
        self.note = text
        log.info("%s (web): %s", self.name, text)
        self.publish()

    async def choose(self, tree: TaskTree, taken: Callable[[], Collection[str]], robots: Collection[str]) \
            -> Choice | None:
        """Offer what the task allows the person and wait for a click on one of it, offering again whenever that
        changes; None once the task is complete."""
        self.doing = None
        self.choosing, self.choices, self.contested = True, [], {}
        try:
            while not tree.complete:
                now = options(tree, taken(), robots)
                if now != (self.choices, self.contested):
                    self.choices, self.contested = now
                    self.publish()
                try:
                    msg = await asyncio.wait_for(self.inputs.get(), POLL_WALL_S)
                except TimeoutError:
                    continue
                if msg.node is None:
                    continue  # an answer to a question no longer asked
                choices, _ = options(tree, taken(), robots)
                obj = tree.behaviors[msg.node].object if msg.node in tree.behaviors else msg.node
                if msg.node not in choices:
                    self.say(f"the {obj} is not yours to take now; choose again")
                    continue
                self.choosing = False
                self.doing = msg.node
                self.say(f"you reach for the {obj}")
                return Choice(msg.node, obj)
            return None
        finally:
            self.choosing = False
            self.publish()

    async def ask(self, q: Question) -> Decision:
        """Put the robot's question on the page and wait for the person's Yes (I continue) or No (take it)."""
        self.question = OpenQuestion(id=q.id, robot=q.robot, node=q.node, object=q.object, asked_sim=self.sim_time(),
                                     timeout_s=self.dialog_timeout_s)
        self.say(f"{q.robot} also wants the {q.object}. Do you continue with it?")
        try:
            while True:
                msg = await self.inputs.get()
                if msg.question == q.id and msg.decision is not None:
                    return msg.decision
        finally:
            self.question = None
            self.publish()
