"""Robot reaction to a person, through `hrteam run` (real processes): from the person's decision to the robot's
model of them turning active, to the question, and to the robot leaving the behavior.

The coordination case (c) of tests/test_e2e_coordination.py: baxter goes for the cup, the person turns to it
and answers "I continue". Each run's events give, in simulated seconds after the person starts reaching: the
first recognised intent, the robot's model of the person turning active, the question, and the robot's own
node leaving "working" (its arm has stopped). Prints medians and spreads over the runs; asserts nothing.

    .venv/bin/python bench/bench_reaction.py [--runs 5] [--speed 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "tests" / "scenarios" / "one-robot-one-person.yaml"
NODE = "PLACE-cup"


def scenario(path: Path) -> None:
    doc = yaml.safe_load(BASE.read_text())
    doc["humans"][0]["policy"].update({"script": [{"object": "cup", "wait_s": 0.3, "answer": "continue"}]})
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def once(seed: int, speed: float) -> dict[str, float] | None:
    """Delays (simulated s) after the person starts reaching for the cup, or None if that never happened."""
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / "case.yaml"
        scenario(scen)
        out = Path(tmp) / "run"
        subprocess.run([sys.executable, "-m", "cli", "run", str(scen), "--speed", str(speed), "--seed", str(seed),
                        "--out", str(out), "--quiet", "--timeout", "120"], cwd=ROOT, capture_output=True, timeout=200)
        events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    reach = next((e for e in events if e.get("truth") == "reaching" and e.get("node") == NODE), None)
    if reach is None:
        return None
    t0 = reach["t"]

    def first(pred) -> float | None:  # noqa: ANN001
        hit = next((e for e in events if e["t"] >= t0 - 1.0 and pred(e)), None)
        return None if hit is None else (hit["t"] - t0) * speed

    delays = {
        "intent": first(lambda e: e.get("kind") == "intent" and e.get("node") == NODE),
        "model active": first(lambda e: e["agent"].endswith("/model:person") and e.get("node") == NODE
                              and e.get("state") == "working"),
        "question": first(lambda e: e.get("kind") == "question" and e.get("node") == NODE),
        "robot left it": first(lambda e: e["agent"] == "baxter" and e.get("node") == NODE
                               and e.get("state") == "inactive" and "person continues" in e.get("detail", "")),
    }
    return {k: v for k, v in delays.items() if v is not None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--speed", type=float, default=3.0)
    args = ap.parse_args()
    runs = [once(seed, args.speed) for seed in range(1, args.runs + 1)]
    got = [r for r in runs if r]
    print(f"robot reaction to a person (case c, person continues): {len(got)}/{args.runs} runs "
          f"at --speed {args.speed:g}")
    print("  simulated seconds after the person starts reaching (events' wall clock x speed)")
    print(f"  {'':<16}{'n':>3}{'median':>9}{'min':>8}{'max':>8}")
    for key in ("intent", "model active", "question", "robot left it"):
        xs = [r[key] for r in got if key in r]
        if xs:
            print(f"  {key:<16}{len(xs):>3}{statistics.median(xs):>8.2f}s{min(xs):>7.2f}s{max(xs):>7.2f}s")
        else:
            print(f"  {key:<16}{0:>3}        -")


if __name__ == "__main__":
    main()
