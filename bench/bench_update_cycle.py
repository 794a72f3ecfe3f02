"""Cost of one TaskTree update cycle on generated trees of 10 to 10,000 behaviors (THEN/AND/OR mixed evenly).

Three figures per size, median and p90 in microseconds:
  steady   - nothing changed since the last cycle (the common case: potentials move, the tree does not);
  changed  - a behavior was started or released just before the cycle, so activation is re-derived;
  run      - cycles of a whole single-teammate execution (start, finish, pick next) from fresh to complete.
Balanced trees first, then a flat AND (every behavior eligible at once) as the worst steady case.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import itertools
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.tree import AndNode, GoalNode, OrNode, TaskTree, ThenNode, TreeNode, place  # noqa: E402

KINDS: tuple[type[GoalNode], ...] = (ThenNode, AndNode, OrNode)


def flat_and(n_behaviors: int) -> TaskTree:
    """The worst case for a steady cycle: every behavior eligible at once."""
    return TaskTree(AndNode("all", *(place(f"o{i}") for i in range(n_behaviors))))


def generate(n_behaviors: int, branching: int = 4, seed: int = 0) -> TaskTree:
    """A balanced tree of exactly ``n_behaviors`` leaves whose goal kinds cycle THEN, AND, OR."""
    rng = random.Random(seed)
    ids = itertools.count()
    kinds = itertools.cycle(KINDS)

    def node(n: int) -> TreeNode:
        if n == 1:
            return place(f"o{next(ids)}")
        width = min(branching, n)
        sizes = [n // width + (i < n % width) for i in range(width)]
        rng.shuffle(sizes)
        kind = next(kinds)
        return kind(f"{kind.kind}{next(ids)}", *(node(s) for s in sizes))

    return TaskTree(node(n_behaviors))


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def bench(n: int, make: Callable[[int], TaskTree] = generate) -> dict[str, list[float]]:
    rng = random.Random(n)
    tree = make(n)
    potentials = {b: rng.uniform(0.1, 10.0) for b in tree.behaviors}
    clock = time.perf_counter
    rounds = max(200, min(5000, 200_000 // n))
    out: dict[str, list[float]] = {"steady": [], "changed": [], "run": []}

    tree.update(potentials)
    for _ in range(rounds):
        t0 = clock()
        tree.update(potentials)
        out["steady"].append(clock() - t0)

    for i in range(rounds):
        frontier = tree.eligible()
        name = frontier[i % len(frontier)]
        tree.set_working(name, "r2")
        t0 = clock()
        tree.update(potentials)
        out["changed"].append(clock() - t0)
        tree.clear_working(name, "r2")
        tree.update(potentials)

    for _ in range(max(1, 2000 // n)):
        run = make(n)
        while not run.complete:
            t0 = clock()
            choice = run.update(potentials)
            out["run"].append(clock() - t0)
            assert choice is not None
            run.set_working(choice, "r1")
            run.set_done(choice, "r1")
    return out


def main() -> None:
    print(f"TaskTree.update cost, microseconds (python {sys.version.split()[0]})")
    print(f"{'tree':>8} {'behaviors':>9} {'nodes':>6} {'eligible':>8} | {'steady med':>10} {'p90':>7} | "
          f"{'changed med':>11} {'p90':>7} | {'run med':>8} {'p90':>7}")
    cases: list[tuple[str, Callable[[int], TaskTree], int]] = [
        ("balanced", generate, n) for n in (10, 100, 1000, 10000)
    ]
    cases += [("flat AND", flat_and, n) for n in (1000, 10000)]
    for label, make, n in cases:
        tree = make(n)
        figures = bench(n, make)
        cols = []
        for key in ("steady", "changed", "run"):
            xs = [x * 1e6 for x in figures[key]]
            cols.append((statistics.median(xs), percentile(xs, 0.9)))
        print(
            f"{label:>8} {n:>9} {len(tree.nodes):>6} {len(tree.eligible()):>8} | "
            f"{cols[0][0]:>10.1f} {cols[0][1]:>7.1f} | {cols[1][0]:>11.1f} {cols[1][1]:>7.1f} | "
            f"{cols[2][0]:>8.1f} {cols[2][1]:>7.1f}"
        )


if __name__ == "__main__":
    main()
