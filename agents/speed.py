"""How fast a run's simulation goes against the wall clock, and which process holds it back.

The world server steps simulated time at ``--speed`` times the wall clock when the machine keeps up; when it
does not, nothing else tells the user. ``SpeedMeter`` turns the world's states (simulated time, as received at
wall time) into the achieved speed, over the last few wall seconds and over the whole run, and says once when
the world has run under ``slow_ratio`` of the asked speed for ``slow_for_wall_s``; ``team_speed`` is the figure
a finished run reports, from its events. ``busiest`` names the process that used the most CPU between two
samples of ``cpu_seconds``. Pure but for ``cpu_seconds``, which reads ``/proc``.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

WINDOW_WALL_S = 5.0  # the "now" figure: simulated seconds per wall second over this much recent wall time
SLOW_RATIO = 0.8  # under this share of the asked speed the world counts as falling behind
SLOW_FOR_WALL_S = 5.0  # ... and for this long before the launcher warns


@dataclass(slots=True)
class SpeedMeter:
    """Achieved speed from ``(wall, sim)`` samples: the world's simulated time at the wall time it arrived."""

    asked: float
    window_wall_s: float = WINDOW_WALL_S
    slow_ratio: float = SLOW_RATIO
    slow_for_wall_s: float = SLOW_FOR_WALL_S
    _samples: deque[tuple[float, float]] = field(default_factory=deque)
    _first: tuple[float, float] | None = None
    _slow_since: float | None = None
    _warned: bool = False

    def observe(self, wall: float, sim: float) -> None:
        """Take one world state: its simulated time ``sim`` (s), received at ``wall`` (s, any monotonic clock)."""
        if self._samples and sim < self._samples[-1][1]:
            return  # an older state overtaken by a newer one on the way
        if self._first is None:
            self._first = (wall, sim)
        self._samples.append((wall, sim))
        while len(self._samples) > 2 and wall - self._samples[1][0] >= self.window_wall_s:
            self._samples.popleft()
        now = self.recent()
        if now is None or now >= self.slow_ratio * self.asked:
            self._slow_since = None
        elif self._slow_since is None:
            self._slow_since = wall

    def restart(self) -> None:
        """Count from the next state on: the team has begun (the world runs alone, and fast, while the others
        start, which is no speed the team achieves)."""
        self._samples.clear()
        self._first = None
        self._slow_since = None

    def recent(self) -> float | None:
        """Simulated seconds per wall second over the last ``window_wall_s`` (None until half of it is seen)."""
        if len(self._samples) < 2:
            return None
        (w0, s0), (w1, s1) = self._samples[0], self._samples[-1]
        if w1 - w0 < self.window_wall_s / 2:
            return None
        return (s1 - s0) / (w1 - w0)

    def overall(self) -> float | None:
        """Simulated seconds per wall second from the first state to the latest (None before a second state)."""
        if self._first is None or not self._samples:
            return None
        (w0, s0), (w1, s1) = self._first, self._samples[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else None

    def warn_due(self, wall: float) -> bool:
        """True once: the first time the world has run under ``slow_ratio`` of the asked speed for
        ``slow_for_wall_s`` up to ``wall``."""
        if self._warned or self._slow_since is None or wall - self._slow_since < self.slow_for_wall_s:
            return False
        self._warned = True
        return True


def team_speed(events: Iterable[Mapping[str, Any]]) -> float | None:
    """Simulated seconds per wall second of the team at work: between the first and the last event that carries
    a simulated time (``t``, wall s, and ``sim_time``); None with fewer than two. The world's states say more
    often how fast it runs, but it also runs alone before the team starts and after it is done."""
    timed = sorted((float(e["t"]), float(e["sim_time"])) for e in events
                   if e.get("sim_time") is not None and e.get("t") is not None)
    if len(timed) < 2 or timed[-1][0] <= timed[0][0]:
        return None
    (w0, s0), (w1, s1) = timed[0], timed[-1]
    return (s1 - s0) / (w1 - w0)


def busiest(before: Mapping[str, float], after: Mapping[str, float], wall_s: float) -> tuple[str, float] | None:
    """The process that used the most CPU between two samples of its CPU seconds, and its share of one core;
    None when no process is in both samples or no wall time passed."""
    used = {name: after[name] - before[name] for name in after if name in before}
    if not used or wall_s <= 0:
        return None
    name = max(used, key=lambda n: used[n])
    return name, used[name] / wall_s


def cpu_seconds(pid: int) -> float | None:
    """User plus system CPU seconds process ``pid`` has used (Linux ``/proc``); None where it cannot be read."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks  # utime and stime, fields 14 and 15 of stat(5)


def descendants(root: int) -> list[int]:
    """``root`` and every process below it (Linux ``/proc``), for the benches that sum a team's CPU."""
    below: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        below.setdefault(ppid, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(below.get(pid, []))
    return out
