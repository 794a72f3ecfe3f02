"""The words messages and logic share, each defined once: a leaf module that imports nothing of the project.

They are ``Literal``s, so a message carries the word itself (the wire format is the string) and pydantic
rejects any other; the tree, the claim book, the person and the world name their states with the same types.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["Decision", "HandAction", "NodeState", "Outcome", "Reason", "TruthState"]

NodeState = Literal["inactive", "active", "working", "done"]
"""A behavior node's state in a teammate's tree (``agents.tree``, ``NodeReport``, ``NodeEvent``)."""

Reason = Literal["free", "working", "done", "earlier-claim", "excluded"]
"""Why a peer granted or denied a claim (``agents.claims``, ``ClaimReply``)."""

TruthState = Literal["idle", "deciding", "reaching", "carrying", "placed", "conceded", "done"]
"""What a simulated person is truly doing (``agents.human``, ``HumanTruth``)."""

HandAction = Literal["move", "hold", "grasp", "release"]
"""What a person's hand is told to do (``HandCommand``, ``HandResult``, ``world.hand``)."""

Decision = Literal["continue", "concede"]
"""A person's answer to a robot's question (``agents.human_policy``, ``DialogAnswer``, the scenario's scripts)."""

Outcome = Literal["placed", "failed", "refused", "busy", "rejected", "stopped"]
"""What the world did with a pick-and-place command (``world.motion``, ``world.server``, ``PickPlaceResult``)."""
