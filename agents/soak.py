"""Soak: one scenario run episode after episode under injected faults, every episode checked against the invariants.

Each episode is an ordinary ``hrteam run`` (``run_team``) with its own seed, so a violation's seed reproduces it
with ``hrteam run SCENARIO --seed S`` and the same fault flags. What an episode counts comes from what it wrote:
``summary.json`` (success, how it ended, makespan, claims lost, the invariant violations) and each process's log
line ``faults injected: ...`` (messages the fault layer dropped).
"""

from __future__ import annotations

import re
import statistics
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

from agents.team import RunOptions, run_team
from scenarios.schema import Scenario

__all__ = ["Episode", "SoakReport", "injected_counts", "percentile", "soak"]

FAULT_LINE = re.compile(r"faults injected: sent (\d+) lost (\d+) duplicated (\d+) delayed (\d+) reordered (\d+)")


@dataclass(frozen=True)
class Episode:
    """What one episode did, as read back from its run folder."""

    seed: int
    success: bool
    ended: str
    makespan_sim_s: float | None
    violations: tuple[str, ...]
    claims_lost: int
    sent: int
    lost: int
    left: tuple[str, ...]
    out_dir: Path
    crashed: tuple[str, ...] = ()  # robots that died unplanned while the rest of the team carried on

    @property
    def clean_failure(self) -> bool:
        """The run stopped by itself and said why (the physics can defeat a task); a hang or a crash is not clean."""
        return not self.success and not self.violations and "task cannot complete" in self.ended


def injected_counts(run_dir: Path) -> tuple[int, int]:
    """(messages sent, messages the fault layer dropped) summed over every process log of one run."""
    sent = lost = 0
    for log in run_dir.glob("*.log"):
        for m in FAULT_LINE.finditer(log.read_text(errors="replace")):
            sent += int(m.group(1))
            lost += int(m.group(2))
    return sent, lost


def percentile(values: list[float], q: float) -> float:
    """The ``q`` quantile (0..1) by linear interpolation; NaN for no values."""
    if not values:
        return float("nan")
    xs = sorted(values)
    k = (len(xs) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


@dataclass
class SoakReport:
    """Every episode of a soak and the figures over them."""

    scenario: str
    faults: str
    episodes: list[Episode] = field(default_factory=list)

    @property
    def violations(self) -> list[tuple[int, str]]:
        return [(e.seed, v) for e in self.episodes for v in e.violations]

    @property
    def hung(self) -> list[Episode]:
        """Episodes that ended neither in success nor in a clean, reported failure (a timeout or a dead process),
        and those in which a robot crashed even though the others finished."""
        return [e for e in self.episodes if e.crashed or (not e.success and not e.clean_failure and not e.violations)]

    @property
    def ok(self) -> bool:
        return not self.violations and not self.hung

    def text(self) -> str:
        eps = self.episodes
        n = len(eps)
        done = sum(e.success for e in eps)
        spans = [e.makespan_sim_s for e in eps if e.success and e.makespan_sim_s is not None]
        sent = sum(e.sent for e in eps)
        lost = sum(e.lost for e in eps)
        lines = [
            f"soak {self.scenario}: {n} episodes, faults {self.faults}",
            f"  completed      {done}/{n} ({100.0 * done / n if n else 0:.0f} %)",
            f"  clean failures {sum(e.clean_failure for e in eps)} (the run reported why it could not complete)",
            f"  hangs/crashes  {len(self.hung)}"
            + "".join(f"\n    seed {e.seed}: {'; '.join(e.crashed) or e.ended}" for e in self.hung),
            f"  makespan       median {statistics.median(spans) if spans else float('nan'):.1f} s, "
            f"p95 {percentile(spans, 0.95):.1f} s (simulated, first claim to last placement, completed episodes)",
            f"  claims lost    {sum(e.claims_lost for e in eps)}",
            f"  injected lost  {lost} of {sent} messages ({100.0 * lost / sent if sent else 0:.1f} %)",
        ]
        if any(e.left for e in eps):
            lines.append(f"  killed         {sum(len(e.left) for e in eps)} teammates over the soak")
        kinds = Counter(v.split(":", 1)[0] for _, v in self.violations)
        lines.append(f"  violations     {sum(kinds.values())}" + (":" if kinds else ""))
        for kind, count in kinds.most_common():
            seeds = sorted({s for s, v in self.violations if v.split(":", 1)[0] == kind})
            lines.append(f"    {kind}: {count} (seeds {', '.join(map(str, seeds))})")
        return "\n".join(lines)


def episode_of(seed: int, summary: dict, out_dir: Path) -> Episode:
    """An episode from its ``summary.json``: a run that reported it cannot complete is a clean failure, so
    "incomplete" is then no violation (every other invariant still is)."""
    sent, lost = injected_counts(out_dir)
    violations = tuple(summary.get("violations", ()))
    if "task cannot complete" in str(summary.get("ended", "")):
        violations = tuple(v for v in violations if not v.startswith("incomplete"))
    return Episode(
        seed=seed, success=bool(summary.get("success")), ended=str(summary.get("ended", "")),
        makespan_sim_s=summary.get("task_sim_s"), violations=violations,
        claims_lost=int(summary.get("conflicts", 0)), sent=sent, lost=lost,
        left=tuple(summary.get("left", ())), out_dir=out_dir, crashed=tuple(summary.get("crashed", ())),
    )


async def soak(
    scenario: Scenario, scenario_path: Path, out_dir: Path, runs: int, opts: RunOptions, report: SoakReport,
    say=print,
) -> SoakReport:
    """Run ``runs`` episodes with seeds ``opts.seed``, ``opts.seed + 1``, ...; one line per episode as it ends.
    Episodes are added to ``report`` as they end, so an interrupted soak still reports the ones that did."""
    for i in range(runs):
        seed = opts.seed + i
        ep_dir = out_dir / f"episode-{i:03d}-seed-{seed}"
        ep_opts = replace(opts, seed=seed, quiet=True)
        result = await run_team(scenario, scenario_path, ep_dir, ep_opts)
        ep = episode_of(seed, result.summary, ep_dir)
        report.episodes.append(ep)
        mark = "ok" if ep.success else ("clean failure" if ep.clean_failure else "HUNG/CRASHED")
        say(f"soak: episode {i + 1}/{runs} seed {seed}: {mark}; {ep.ended}; "
            f"makespan {ep.makespan_sim_s} s; {len(ep.violations)} violations")
    return report
