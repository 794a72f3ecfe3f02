"""Seeded fault injection on outgoing messages: latency with jitter, loss, duplication and reordering.

It sits in ``Bus.publish``, so every message kind passes through it; a plan applies only to the key
expressions it names. Decisions come from one seeded generator, so a seed reproduces a run's faults.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import zenoh


@dataclass(frozen=True)
class FaultPlan:
    """What to do to outgoing messages on ``keys`` (Zenoh key expressions relative to nothing: full keys)."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    keys: tuple[str, ...] = ("hrteam/**",)
    seed: int = 0

    @property
    def active(self) -> bool:
        return any((self.latency_ms, self.jitter_ms, self.loss, self.dup, self.reorder))


@dataclass
class FaultCounts:
    sent: int = 0
    lost: int = 0
    duplicated: int = 0
    delayed: int = 0
    reordered: int = 0


@dataclass
class FaultInjector:
    """Turns one publish into zero, one or two deliveries, each with a delay in seconds."""

    plan: FaultPlan
    counts: FaultCounts = field(default_factory=FaultCounts)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.plan.seed)
        self._exprs = [zenoh.KeyExpr(k) for k in self.plan.keys]
        self._matches: dict[str, bool] = {}

    def applies(self, key: str) -> bool:
        hit = self._matches.get(key)
        if hit is None:
            ke = zenoh.KeyExpr(key)
            hit = self._matches[key] = any(e.intersects(ke) for e in self._exprs)
        return hit

    def _delay(self) -> float:
        p = self.plan
        d = p.latency_ms + (self._rng.uniform(-p.jitter_ms, p.jitter_ms) if p.jitter_ms else 0.0)
        if p.reorder and self._rng.random() < p.reorder:
            self.counts.reordered += 1
            d += p.latency_ms + p.jitter_ms + self._rng.uniform(5.0, 50.0)
        return max(0.0, d) / 1000.0

    def deliveries(self, key: str) -> list[float]:
        """The delays (s) at which to actually put this message; empty when it is lost."""
        self.counts.sent += 1
        if not self.plan.active or not self.applies(key):
            return [0.0]
        p = self.plan
        if p.loss and self._rng.random() < p.loss:
            self.counts.lost += 1
            return []
        out = [self._delay()]
        if p.dup and self._rng.random() < p.dup:
            self.counts.duplicated += 1
            out.append(self._delay())
        if any(out):
            self.counts.delayed += 1
        return out
