"""The one place that names every key expression on the bus.

Every key starts with ``hrteam/<team>/`` so that several teams can share a network without crosstalk.
"""

from __future__ import annotations

import re

_NAME = re.compile(r"^[A-Za-z0-9_.:-]+$")
ROOT = "hrteam"


def _check(*parts: str) -> None:
    for p in parts:
        if not _NAME.match(p):
            raise ValueError(f"not a valid key chunk: {p!r}")


class Keys:
    """Key expressions for one team."""

    def __init__(self, team: str) -> None:
        _check(team)
        self.team = team
        self.prefix = f"{ROOT}/{team}"

    # world -> everyone
    def world_state(self) -> str:
        return f"{self.prefix}/world/state"

    # robot -> world: pick-and-place commands, and the world's replies
    def world_command(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/world/command/{robot}"

    def world_commands(self) -> str:
        return f"{self.prefix}/world/command/*"

    def world_reply(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/world/reply/{robot}"

    def world_replies(self) -> str:
        return f"{self.prefix}/world/reply/*"

    # world -> grasp module: each robot's head camera (binary frames, see bus.messages.encode_frame)
    def camera(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/camera/{robot}"

    def cameras(self) -> str:
        return f"{self.prefix}/camera/*"

    # grasp module -> robot: per-object filtered grasp scores
    def grasp_scores(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/grasp/{robot}"

    def grasp_scores_all(self) -> str:
        return f"{self.prefix}/grasp/*"

    # person -> world: hand motion; world -> person: results; robot -> world: stop the arm
    def world_hand(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/world/hand/{human}"

    def world_hands(self) -> str:
        return f"{self.prefix}/world/hand/*"

    def world_hand_reply(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/world/hand_reply/{human}"

    def world_hand_replies(self) -> str:
        return f"{self.prefix}/world/hand_reply/*"

    def world_stop(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/world/stop/{robot}"

    def world_stops(self) -> str:
        return f"{self.prefix}/world/stop/*"

    # person -> evaluation only: the true intent (no teammate subscribes)
    def truth(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/truth/{human}"

    def truths(self) -> str:
        return f"{self.prefix}/truth/*"

    # robot -> recorder: intents recognised from the hand
    def intent(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/intent/{robot}"

    def intents(self) -> str:
        return f"{self.prefix}/intent/*"

    # robot <-> person: yes/no questions on conflicts
    def question(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/dialog/question/{human}"

    def questions(self) -> str:
        return f"{self.prefix}/dialog/question/*"

    def answer(self, robot: str) -> str:
        _check(robot)
        return f"{self.prefix}/dialog/answer/{robot}"

    def answers(self) -> str:
        return f"{self.prefix}/dialog/answer/*"

    # person <-> dashboard: a person played from the browser (``--human NAME=web``): what they may do now, and clicks
    def person_prompt(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/person/prompt/{human}"

    def person_prompts(self) -> str:
        return f"{self.prefix}/person/prompt/*"

    def person_input(self, human: str) -> str:
        _check(human)
        return f"{self.prefix}/person/input/{human}"

    # teammate <-> teammate: node status, claims, claim replies
    def status(self, agent: str) -> str:
        _check(agent)
        return f"{self.prefix}/peer/status/{agent}"

    def statuses(self) -> str:
        return f"{self.prefix}/peer/status/*"

    def claim(self, agent: str) -> str:
        _check(agent)
        return f"{self.prefix}/peer/claim/{agent}"

    def claims(self) -> str:
        return f"{self.prefix}/peer/claim/*"

    def claim_reply(self, to: str, sender: str) -> str:
        _check(to, sender)
        return f"{self.prefix}/peer/reply/{to}/{sender}"

    def claim_replies_to(self, to: str) -> str:
        _check(to)
        return f"{self.prefix}/peer/reply/{to}/*"

    def claim_replies_from(self, sender: str) -> str:
        _check(sender)
        return f"{self.prefix}/peer/reply/*/{sender}"

    # teammate -> recorder: every node state change
    def event(self, agent: str) -> str:
        _check(agent)
        return f"{self.prefix}/event/{agent}"

    def events(self) -> str:
        return f"{self.prefix}/event/*"

    # liveliness tokens: one per live process
    def alive(self, agent: str) -> str:
        _check(agent)
        return f"{self.prefix}/alive/{agent}"

    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    def everything(self) -> str:
        """Every key of this team (what a router relays)."""
        return f"{self.prefix}/**"

    def agent_of_alive(self, key: str) -> str:
        """The agent name a liveliness key announces."""
        return key.rsplit("/", 1)[-1]
