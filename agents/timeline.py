"""Timing diagrams of a run, as in the paper: one panel per teammate, one row per behavior, state bars over time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

COLORS = {"inactive": "#8c564b", "active": "#ff7f0e", "working": "#2ca02c", "done": "#1f77b4"}


TIME = "sim_time"


def spans(events: Sequence[Mapping], agent: str, end: float) -> dict[str, list[tuple[float, float, str]]]:
    """node -> [(start, duration, state)] for one teammate in simulated time, each state lasting until its next
    change."""
    rows: dict[str, list[tuple[float, float, str]]] = {}
    last: dict[str, tuple[float, str]] = {}
    for e in sorted((e for e in events if e["agent"] == agent and "state" in e), key=lambda e: e["t"]):
        node, t = e["node"], e[TIME]
        if node in last:
            t0, s0 = last[node]
            rows.setdefault(node, []).append((t0, t - t0, s0))
        last[node] = (t, e["state"])
    for node, (t0, s0) in last.items():
        rows.setdefault(node, []).append((t0, max(end - t0, 0.0), s0))
    return rows


def time_range(events: Sequence[Mapping]) -> tuple[float, float]:
    """The simulated span a run's diagram shows: from its first state change (the team reporting in; the world
    clock runs from the launch, seconds of start-up earlier) to just past its last event."""
    times = [e[TIME] for e in events if TIME in e]
    first = min((e[TIME] for e in events if TIME in e and "state" in e), default=0.0)
    end = max(times, default=1.0)
    pad = 0.02 * max(end - first, 1.0)
    return max(0.0, first - pad), end + pad


def _panel(
    ax, events: Sequence[Mapping], agent: str, nodes: Sequence[str], shown: tuple[float, float], title: str,
) -> None:
    rows = spans(events, agent, shown[1])
    for i, node in enumerate(nodes):
        for start, width, state in rows.get(node, []):
            ax.broken_barh([(start, width)], (i - 0.4, 0.8), facecolors=COLORS[state])
    ax.set_yticks(range(len(nodes)), [n.removeprefix("PLACE-") for n in nodes])
    ax.set_ylim(-0.6, len(nodes) - 0.4)
    ax.set_xlim(*shown)
    ax.invert_yaxis()
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("simulated time (s)")


def agents_of(events: Sequence[Mapping]) -> list[str]:
    seen: list[str] = []
    for e in events:
        if "state" in e and e["agent"] not in seen:
            seen.append(e["agent"])
    return seen


def draw(runs: Sequence[tuple[str, Sequence[Mapping]]], nodes: Sequence[str], path: Path) -> Path:
    """Write one row of panels per run (label, events) and one panel per teammate to ``path`` (PNG)."""
    agents = sorted({a for _, ev in runs for a in agents_of(ev)})
    fig, axes = plt.subplots(
        len(runs), max(1, len(agents)), figsize=(5.0 * max(1, len(agents)), 0.35 * len(nodes) * len(runs) + 1.6),
        squeeze=False,
    )
    for r, (label, events) in enumerate(runs):
        shown = time_range(events)
        for c, agent in enumerate(agents):
            _panel(axes[r][c], events, agent, nodes, shown, f"{agent} — {label}" if label else agent)
    fig.legend(handles=[Patch(color=c, label=s) for s, c in COLORS.items()], loc="lower center", ncol=4, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
