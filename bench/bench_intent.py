"""Intent recognition from the hand: accuracy and delay over many random reaches, false intents at rest, cost.

Random layouts of 3-6 objects on a 1.5 x 1.0 m table (top at z = 0.65), a person at the +x edge whose hand
starts from a random rest pose, minimum-jerk reaches with a lateral bulge and observation noise, peak hand
speeds 0.3-1.0 m/s, samples at the world-state rate. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_intent.py [--reaches 1000] [--sigma 0.005] [--hz 30] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from perception.intent import IntentTracker, noisy, reach_path  # noqa: E402
from scenarios.schema import IntentSpec  # noqa: E402

TABLE_Z = 0.65


@dataclass(frozen=True, slots=True)
class Reach:
    """One synthetic trial: object layout, the hand's rest pose and the reach to ``target``."""

    names: tuple[str, ...]
    objects: np.ndarray
    start: np.ndarray
    target: int
    duration: float
    bulge: float
    lateral: np.ndarray


def random_layout(rng: np.random.Generator, n: int, min_gap: float = 0.12) -> np.ndarray:
    """``n`` object centres on the table (x in [-0.7, 0.55], y in [-0.45, 0.45]) at least ``min_gap`` apart."""
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = np.array([rng.uniform(-0.7, 0.55), rng.uniform(-0.45, 0.45), TABLE_Z + rng.uniform(0.0, 0.04)])
        if all(np.linalg.norm(p[:2] - q[:2]) >= min_gap for q in pts):
            pts.append(p)
    return np.array(pts)


def random_reach(rng: np.random.Generator) -> Reach:
    """A random trial: layout, rest pose at the person's (+x) edge, target, duration from a peak speed of
    0.3-1.0 m/s, bulge 0-15 % of the reach's length in a random sideways/up direction."""
    n = int(rng.integers(3, 7))
    objs = random_layout(rng, n)
    start = np.array([rng.uniform(0.7, 0.85), rng.uniform(-0.3, 0.3), rng.uniform(0.75, 0.9)])
    target = int(rng.integers(n))
    goal = objs[target] + np.array([0.0, 0.0, 0.03])
    length = float(np.linalg.norm(goal - start))
    peak = rng.uniform(0.3, 1.0)
    duration = max(1.875 * length / peak, 0.25)
    chord = (goal - start) / length
    lat = rng.normal(size=3)
    lat -= (lat @ chord) * chord
    return Reach(tuple(f"obj{i}" for i in range(n)), objs, start, target, duration, rng.uniform(0.0, 0.15), lat)


def run_reach(
    r: Reach, tracker: IntentTracker, sigma: float, rng: np.random.Generator, hz: float = 30.0,
    rest: float = 0.5, settle: float = 0.3,
) -> tuple[bool, bool, float | None, int]:
    """Play a trial: ``rest`` s at rest, the reach, then ``settle`` s still at the object. Returns (right at the
    reach's last sample, right after settling, delay from reach start to the correct intent that is then held to
    the end of the reach (None if it is not), how many times the estimate changed)."""
    dt = 1.0 / hz
    t_reach = np.arange(0.0, r.duration + 1e-9, dt)
    goal = r.objects[r.target] + np.array([0.0, 0.0, 0.03])
    path = reach_path(r.start, goal, t_reach / r.duration, r.bulge, r.lateral)
    pre = np.repeat(r.start[None], int(rest * hz), axis=0)
    post = np.repeat(path[-1:], int(settle * hz), axis=0)
    hand = noisy(np.concatenate((pre, path, post)), sigma, rng)
    times = np.concatenate((np.arange(-len(pre), 0) * dt, t_reach, t_reach[-1] + np.arange(1, len(post) + 1) * dt))
    end = len(pre) + len(t_reach) - 1
    objects = (r.names, r.objects)
    tracker.reset()
    want = r.names[r.target]
    first_ok: float | None = None
    last = None
    changes = 0
    at_end = False
    got = None
    for k, (t, h) in enumerate(zip(times, hand, strict=True)):
        est = tracker.observe(float(t), h, objects)
        got = est.object if est is not None else None
        if got != last:
            changes += 1
            last = got
        if k <= end:
            if got == want:
                if first_ok is None:
                    first_ok = float(t)
            else:
                first_ok = None
            if k == end:
                at_end = got == want
    delay = max(first_ok, 0.0) if at_end and first_ok is not None else None
    return at_end, got == want, delay, changes


def false_intents_at_rest(
    params: IntentSpec, sigma: float, seconds: float, hz: float, rng: np.random.Generator,
) -> float:
    """Intent onsets per second for a resting hand observed with noise ``sigma`` among random layouts."""
    onsets = 0
    chunks = 20
    for _ in range(chunks):
        objs = random_layout(rng, 5)
        names = tuple(f"obj{i}" for i in range(5))
        start = np.array([rng.uniform(0.7, 0.85), rng.uniform(-0.3, 0.3), rng.uniform(0.75, 0.9)])
        tr = IntentTracker(params)
        n = int(seconds / chunks * hz)
        hand = noisy(np.repeat(start[None], n, axis=0), sigma, rng)
        last = None
        for k in range(n):
            est = tr.observe(k / hz, hand[k], (names, objs))
            got = est.object if est is not None else None
            if got is not None and got != last:
                onsets += 1
            last = got
    return onsets / seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reaches", type=int, default=1000)
    ap.add_argument("--sigma", type=float, nargs="*", default=[0.0, 0.005, 0.01])
    ap.add_argument("--hz", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rest-s", type=float, default=600.0, help="simulated seconds of a resting hand per noise level")
    args = ap.parse_args()
    print(f"intent recognition: {args.reaches} random reaches per noise level, {args.hz:g} Hz samples")
    print(f"{'sigma':>7} {'acc@end':>8} {'acc+0.3s':>8} {'median delay':>14} {'p90 delay':>14} {'chg/reach':>9} "
          f"{'false/s rest':>12} {'us/sample':>9}")
    for sigma in args.sigma:
        params = IntentSpec(observation_noise=max(sigma, 1e-4))
        rng = np.random.default_rng(args.seed)
        tracker = IntentTracker(params)
        right = settled = 0
        delays: list[float] = []
        fracs: list[float] = []
        changes: list[int] = []
        samples = 0
        t0 = time.perf_counter()
        for _ in range(args.reaches):
            r = random_reach(rng)
            ok, ok_settled, delay, ch = run_reach(r, tracker, sigma, rng, args.hz)
            samples += int(r.duration * args.hz) + 1 + int(0.5 * args.hz) + int(0.3 * args.hz)
            right += ok
            settled += ok_settled
            changes.append(ch)
            if delay is not None:
                delays.append(delay)
                fracs.append(delay / r.duration)
        cost = (time.perf_counter() - t0) / samples * 1e6
        rest = false_intents_at_rest(params, sigma, args.rest_s, args.hz, np.random.default_rng(args.seed + 1))
        q = lambda xs, p: float(np.quantile(xs, p)) if xs else float("nan")  # noqa: E731
        print(
            f"{sigma * 1000:5.1f}mm {right / args.reaches:8.1%} {settled / args.reaches:8.1%} "
            f"{q(delays, .5):5.2f}s ({q(fracs, .5):4.0%}) {q(delays, .9):5.2f}s ({q(fracs, .9):4.0%}) "
            f"{statistics.mean(changes):9.2f} {rest:12.3f} {cost:9.1f}"
        )
    print("delay: reach start to the correct intent held until the reach ends (fraction of the reach's duration);")
    print("chg/reach: estimate changes per trial (None->target is 1); "
          "false/s rest: intent onsets per second, hand at rest")


if __name__ == "__main__":
    main()
