"""The paper's experiment: one scenario under both metrics, allocations and outcomes side by side."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from agents.invariants import working_intervals
from agents.team import RunOptions, RunResult, run_team
from agents.timeline import draw
from scenarios.schema import Scenario

METRICS = ("distance", "distance-and-grasp")


# How a robot's event reads when the world refused its command (agents.robot passes "<outcome> <detail>" to
# PeerProtocol.finish, which prefixes "failed: " to any end short of done).
REFUSED = "failed: refused"


def attempts(events: Sequence[Mapping]) -> dict[str, list[tuple[str, str]]]:
    """behavior -> [(teammate, how it ended)] in the order the attempts started: ``placed``; ``refused`` (the
    world's planner found no clear way, so the arm never moved); ``FAILED`` (the arm tried, the physics said no,
    or the work was released)."""
    out: dict[str, list[tuple[str, str]]] = {}
    for iv in sorted(working_intervals(events), key=lambda iv: iv.start):
        how = "placed" if iv.finished else "refused" if iv.detail.startswith(REFUSED) else "FAILED"
        out.setdefault(iv.node, []).append((iv.agent, how))
    return out


def describe(tries: list[tuple[str, str]]) -> str:
    return " -> ".join(f"{agent} {how}" for agent, how in tries) or "-"


def first_scores(run_dir: Path) -> dict[str, dict[str, str]]:
    """object -> {robot: filtered grasp score} when the object was first allocated, from ``grasp_scores.csv``."""
    path = run_dir / "grasp_scores.csv"
    if not path.exists():
        return {}
    out: dict[str, dict[str, str]] = {}
    with path.open(encoding="utf-8", newline="") as f:
        for row in csv.DictReader(f):
            scores = {k: v for k, v in row.items() if k not in ("t", "object", "allocated_to") and v}
            out.setdefault(row["object"], scores)
    return out


def _scores_cell(scores: Mapping[str, str] | None) -> str:
    shown = []
    for robot, value in (scores or {}).items():
        try:
            shown.append(f"{robot} {float(value):.0f}")
        except ValueError:
            continue
    return "  [" + ", ".join(shown) + "]" if shown else ""


def table(
    scenario: Scenario, results: Mapping[str, tuple[RunResult, list[dict]]],
    scores: Mapping[str, Mapping[str, Mapping[str, str]]] | None = None,
) -> str:
    """A plain-text table: one row per behavior, one column per metric (who tried it, in order, and every
    robot's grasp score when it was first allocated, if given per metric), then outcome rows."""
    rows = [["behavior", *results]]
    per_metric = {m: attempts(ev) for m, (_, ev) in results.items()}
    scores = scores or {}
    for b in scenario.behaviors():
        rows.append([b.label, *(
            describe(per_metric[m].get(b.label, [])) + _scores_cell(scores.get(m, {}).get(b.object or ""))
            for m in results
        )])
    rows.append(["success", *(str(r.summary["success"]) for r, _ in results.values())])
    rows.append(["ended", *(r.summary["ended"] for r, _ in results.values())])
    rows.append(["makespan (sim s)", *(str(r.summary.get("makespan_sim_s")) for r, _ in results.values())])
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


async def compare(scenario: Scenario, scenario_path: Path, out_dir: Path, opts: RunOptions) -> tuple[str, dict]:
    """Run both metrics one after the other; write ``compare.png`` with both timelines; return the table."""
    results: dict[str, tuple[RunResult, list[dict]]] = {}
    for metric in METRICS:
        run_opts = RunOptions(**{**opts.__dict__, "metric": metric, "team": f"{opts.team}-{metric}"})
        result = await run_team(scenario, scenario_path, out_dir / metric, run_opts)
        results[metric] = (result, _read_events(out_dir / metric))
    nodes = [b.label for b in scenario.behaviors()]
    draw([(m, ev) for m, (_, ev) in results.items()], nodes, out_dir / "compare.png")
    scores = {m: first_scores(out_dir / m) for m in results}
    return table(scenario, results, scores), {m: r.summary for m, (r, _) in results.items()}


def _read_events(run_dir: Path) -> list[dict]:
    path = run_dir / "events.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
