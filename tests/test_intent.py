"""Intent recognition from synthetic hand paths: straight, curved and noisy minimum-jerk reaches, a resting hand,
two objects on one ray, and a reach that changes target midway. Seeded; figures are printed (``pytest -s``)."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from perception.intent import IntentEstimate, IntentTracker, min_jerk, noisy, reach_path
from scenarios.schema import IntentSpec

pytestmark = pytest.mark.timeout(60)

HZ = 30.0
DT = 1.0 / HZ
Z = 0.65
LIFT = np.array([0.0, 0.0, 0.03])  # the hand closes on a grasp point a little above the object's centre
START = np.array([0.8, 0.0, 0.8])
LAYOUT = {
    "cup": np.array([0.05, 0.18, Z]),
    "sugar": np.array([0.05, -0.18, Z]),
    "teapot": np.array([-0.12, 0.36, Z]),
    "burger": np.array([-0.12, -0.36, Z]),
    "plate": np.array([0.35, 0.0, Z]),
}


def tracker(sigma: float = 0.005) -> IntentTracker:
    return IntentTracker(IntentSpec(observation_noise=max(sigma, 1e-4)))


def play(tr: IntentTracker, times: np.ndarray, hand: np.ndarray, objects) -> list[IntentEstimate | None]:
    return [tr.observe(float(t), h, objects) for t, h in zip(times, hand, strict=True)]


def trial(start, goal, duration, *, bulge=0.0, lateral=None, sigma=0.0, rng=None, rest=0.5, settle=0.0):
    """Times and (noisy) hand samples: ``rest`` s still at ``start``, the reach, ``settle`` s still at the goal."""
    rng = rng or np.random.default_rng(0)
    tr_ = np.arange(0.0, duration + 1e-9, DT)
    path = reach_path(start, goal, tr_ / duration, bulge, lateral)
    pre = np.repeat(np.asarray(start, float)[None], int(rest * HZ), axis=0)
    post = np.repeat(path[-1:], int(settle * HZ), axis=0)
    times = np.concatenate((np.arange(-len(pre), 0) * DT, tr_, tr_[-1] + np.arange(1, len(post) + 1) * DT))
    return times, noisy(np.concatenate((pre, path, post)), sigma, rng), len(pre), len(tr_)


def names(ests) -> list[str | None]:
    return [e.object if e is not None else None for e in ests]


def settled_from(got: list[str | None], want: str, times: np.ndarray, upto: int) -> float | None:
    """Time from which ``want`` is held through sample ``upto`` (None if it is not held at ``upto``)."""
    if got[upto] != want:
        return None
    k = upto
    while k > 0 and got[k - 1] == want:
        k -= 1
    return float(times[k])


def changes(got: list[str | None]) -> int:
    return sum(1 for a, b in pairwise(got) if a != b)


# ---------------------------------------------------------------------------------------------- straight reaches
@pytest.mark.parametrize("target", sorted(LAYOUT))
def test_straight_reach_recognised_early(target: str) -> None:
    tr = tracker(0.0)
    duration = 1.0
    times, hand, pre, n = trial(START, LAYOUT[target] + LIFT, duration)
    got = names(play(tr, times, hand, LAYOUT))
    end = pre + n - 1
    since = settled_from(got, target, times, end)
    assert since is not None, got
    frac = since / duration
    print(f"straight reach to {target}: right from {frac:.0%} of the reach")
    assert frac <= 0.75
    assert all(g in (None, target) for g in got[: pre + 1])  # nothing before the hand moves
    assert changes(got) <= 2


def test_estimate_fields_and_array_inputs() -> None:
    tr = tracker(0.0)
    names_ = tuple(LAYOUT)
    pos = np.stack([LAYOUT[k] for k in names_])
    times, hand, pre, n = trial(START, LAYOUT["cup"] + LIFT, 1.0)
    ests = [tr.observe(float(t), h, (names_, pos)) for t, h in zip(times, hand, strict=True)]
    e = ests[pre + n - 1]
    assert isinstance(e, IntentEstimate) and e.object == "cup"
    assert 0.0 <= e.confidence <= 1.0 and e.speed >= 0.0 and 0.0 <= e.angle_deg <= 180.0
    assert e.t == pytest.approx(times[pre + n - 1]) and e.since <= e.t
    mid = ests[pre + int(0.8 * n)]
    assert mid is not None and mid.object == "cup" and mid.confidence > 0.3 and mid.speed > 0.2


def test_min_jerk_profile() -> None:
    s = min_jerk(np.array([0.0, 0.5, 1.0, 1.5]))
    assert s.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.0])
    p = reach_path([0, 0, 0], [1, 0, 0], np.array([0.5]), bulge=0.1)
    assert p[0] == pytest.approx([0.5, 0.1, 0.0])  # bulge is 10 % of the length at mid-reach


# ---------------------------------------------------------------------------------------------- curved reaches
@pytest.mark.parametrize("bulge", [0.08, 0.15, -0.08, -0.15])
@pytest.mark.parametrize("target", ["cup", "burger", "plate"])
def test_curved_reach(target: str, bulge: float) -> None:
    tr = tracker(0.0)
    times, hand, pre, n = trial(START, LAYOUT[target] + LIFT, 1.2, bulge=bulge)
    got = names(play(tr, times, hand, LAYOUT))
    since = settled_from(got, target, times, pre + n - 1)
    assert since is not None, got
    print(f"curved reach (bulge {bulge:+.0%}) to {target}: right from {since / 1.2:.0%}")


# ---------------------------------------------------------------------------------------------- noise
@pytest.mark.parametrize("sigma", [0.005, 0.010])
def test_noisy_reaches_to_the_layout(sigma: float) -> None:
    rng = np.random.default_rng(7)
    for target in LAYOUT:
        for _ in range(5):
            tr = tracker(sigma)
            times, hand, pre, n = trial(START, LAYOUT[target] + LIFT, rng.uniform(0.8, 1.5),
                                        bulge=rng.uniform(-0.12, 0.12), sigma=sigma, rng=rng)
            got = names(play(tr, times, hand, LAYOUT))
            assert got[pre + n - 1] == target, (target, got)
            assert changes(got) <= 3


def _random_trial(rng: np.random.Generator):
    n = int(rng.integers(3, 7))
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = np.array([rng.uniform(-0.7, 0.55), rng.uniform(-0.45, 0.45), Z + rng.uniform(0, 0.04)])
        if all(np.linalg.norm(p[:2] - q[:2]) >= 0.12 for q in pts):
            pts.append(p)
    objs = np.array(pts)
    start = np.array([rng.uniform(0.7, 0.85), rng.uniform(-0.3, 0.3), rng.uniform(0.75, 0.9)])
    target = int(rng.integers(n))
    goal = objs[target] + LIFT
    duration = max(1.875 * float(np.linalg.norm(goal - start)) / rng.uniform(0.3, 1.0), 0.25)
    lat = rng.normal(size=3)
    return tuple(f"o{i}" for i in range(n)), objs, start, target, goal, duration, rng.uniform(0, 0.15), lat


@pytest.mark.parametrize("sigma", [0.005, 0.010])
def test_random_reaches_accuracy_and_delay(sigma: float) -> None:
    rng = np.random.default_rng(2024)
    tr = tracker(sigma)
    right = 0
    fracs: list[float] = []
    trials = 200
    for _ in range(trials):
        nm, objs, start, target, goal, duration, bulge, lat = _random_trial(rng)
        tr.reset()
        times, hand, pre, n = trial(start, goal, duration, bulge=bulge, lateral=lat, sigma=sigma, rng=rng)
        got = names(play(tr, times, hand, (nm, objs)))
        since = settled_from(got, nm[target], times, pre + n - 1)
        if since is not None:
            right += 1
            fracs.append(max(since, 0.0) / duration)
    acc = right / trials
    print(f"sigma {sigma * 1000:.0f} mm: {acc:.1%} right at end of reach; delay median {np.median(fracs):.0%}, "
          f"p90 {np.quantile(fracs, 0.9):.0%} of the reach")
    assert acc >= 0.90
    assert np.median(fracs) <= 0.75


# ---------------------------------------------------------------------------------------------- rest
@pytest.mark.parametrize("sigma", [0.005, 0.010])
def test_hand_at_rest_gives_no_intent(sigma: float) -> None:
    rng = np.random.default_rng(3)
    for start in (START, np.array([0.6, 0.2, 0.75]), np.array([0.3, -0.1, 0.72])):
        tr = tracker(sigma)
        hand = noisy(np.repeat(start[None], int(20 * HZ), axis=0), sigma, rng)
        got = names(play(tr, np.arange(len(hand)) * DT, hand, LAYOUT))
        assert got == [None] * len(got)


def test_intent_held_through_a_pause_then_dropped() -> None:
    """After a reach that stops short of the object the intent is held briefly (decaying), then dropped."""
    tr = tracker(0.005)
    goal = START + 0.6 * (LAYOUT["cup"] + LIFT - START)  # towards the cup, stopping 0.3 m short: no contact
    times, hand, pre, n = trial(START, goal, 0.8, settle=2.0, sigma=0.005)
    ests = play(tr, times, hand, LAYOUT)
    end = pre + n - 1
    assert ests[end] is not None and ests[end].object == "cup"
    held = [e for e in ests[end : end + int(0.3 * HZ)] if e is not None]
    assert held and held[-1].confidence < ests[end].confidence
    assert ests[-1] is None
    assert changes(names(ests)) == 2  # None -> cup -> None


def test_intent_kept_while_grasping_at_the_object() -> None:
    tr = tracker(0.005)
    times, hand, pre, n = trial(START, LAYOUT["sugar"] + LIFT, 1.0, settle=3.0, sigma=0.005)
    got = names(play(tr, times, hand, LAYOUT))
    assert got[-1] == "sugar" and changes(got) == 1


# ---------------------------------------------------------------------------------------------- one ray, two objects
@pytest.mark.parametrize("sigma", [0.0, 0.005])
@pytest.mark.parametrize("which", ["near", "far"])
def test_two_objects_on_one_ray(which: str, sigma: float) -> None:
    """Near object 0.25 m and far 0.45 m from the start on one ray: the stopping cue picks the right one."""
    ray = np.array([-1.0, 0.3, -0.25])
    ray /= np.linalg.norm(ray)
    objects = {"near": START + 0.25 * ray, "far": START + 0.45 * ray, "side": np.array([0.2, -0.4, Z])}
    rng = np.random.default_rng(11)
    worst = 0.0
    for k in range(10 if sigma else 1):
        duration = 0.8 + 0.1 * k
        tr = tracker(sigma)
        times, hand, pre, n = trial(START, objects[which], duration, sigma=sigma, rng=rng)
        got = names(play(tr, times, hand, objects))
        since = settled_from(got, which, times, pre + n - 1)
        assert since is not None, got
        worst = max(worst, since / duration)
        other = "far" if which == "near" else "near"
        assert other not in got[pre + int(0.8 * n) :]
    print(f"one ray, target {which}, sigma {sigma * 1000:.0f} mm: right from {worst:.0%} of the reach (worst)")
    # far: the accelerating hand has already come further than the near object is ahead; near: only once the
    # deceleration shows in the window (a 0.4 s window lags 0.2 s, a quarter of these short reaches)
    assert worst <= (0.7 if which == "far" else 0.95)


# ---------------------------------------------------------------------------------------------- change of mind
@pytest.mark.parametrize("first,second", [("cup", "sugar"), ("burger", "plate"), ("teapot", "burger")])
def test_reach_that_changes_target(first: str, second: str) -> None:
    """Flash-Henis superposition: the reach to ``first`` is overtaken midway by one from there to ``second``."""
    rng = np.random.default_rng(5)
    T1, T2, ts = 1.0, 0.9, 0.55
    t = np.arange(-0.5, ts + T2 + 0.3, DT)
    a, b = LAYOUT[first] + LIFT, LAYOUT[second] + LIFT
    hand = START + min_jerk(t / T1)[:, None] * (a - START) + min_jerk((t - ts) / T2)[:, None] * (b - a)
    tr = tracker(0.005)
    got = names(play(tr, t, noisy(hand, 0.005, rng), LAYOUT))
    k_switch = int(np.searchsorted(t, ts + 0.25 * T2))  # the first reach still dominates the motion until then
    assert first in got[:k_switch], got
    assert got[-1] == second
    k2 = next(i for i in range(len(got) - 1, -1, -1) if got[i] != second) + 1
    print(f"change of mind {first}->{second}: switched {t[k2] - ts:.2f} s after the new reach began"
          f" ({(t[k2] - ts) / T2:.0%})")
    assert changes(got) <= 3


def test_noise_model() -> None:
    rng = np.random.default_rng(0)
    h = np.zeros((20000, 3))
    obs = noisy(h, 0.005, rng)
    assert obs.shape == h.shape and abs(obs.std() - 0.005) < 2e-4 and abs(obs.mean()) < 2e-4
    assert noisy(np.ones(3), 0.0, rng).tolist() == [1.0, 1.0, 1.0]
