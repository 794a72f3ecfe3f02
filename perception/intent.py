"""Which object a person is reaching for, inferred from their tracked hand (the paper's Section 2.3).

The paper's rule: the object of interest is the one whose distance to the hand decreases fastest and for
which the angle between the hand's motion and the hand-to-object direction is smallest. ``IntentTracker``
implements it robustly for noisy samples arriving at the world-state rate:

* **Velocity** is a least-squares fit over a sliding window (``window_s``) of hand samples: a quadratic
  ``p(t) = c0 + v (t - t_mid) + a (t - t_mid)^2 / 2`` around the window's mid time. With centred times the
  fitted ``v`` is exactly the straight-line fit's slope (a few mm of noise moves it by ~1 cm/s at 30 Hz,
  never flips it); ``a`` is the hand's acceleration, used only for the stopping-point cue below. The
  hand's current position is the fit evaluated at the newest sample.
* **Approach rate** ``-d|o - p|/dt = v . u`` (``u``: unit vector hand to object) and **angle** between ``v``
  (evaluated ``lead`` of the way from mid-window to now, trading lag against noise) and ``u``, less the
  object's angular half-width ``asin(r / d)`` (``r``: its horizontal half-size, at least ``object_radius``):
  the hand closes on a grasp point on the object, not its centre. Objects beyond ``max_angle_deg`` (or
  behind) are not candidates, and nothing is while the hand's speed is below ``min_speed`` (raised to 4
  standard deviations of the velocity noise implied by ``observation_noise``, so a resting hand's jitter is
  never motion).
* **Score** ``(w_approach * n + w_angle * g) / (w_approach + w_angle)``, where ``g`` is ``cos(angle)``
  rescaled to [0, 1] over the admissible cone (so ``margin`` means the same for any ``max_angle_deg``; cos
  is so flat near 0 that objects 10 degrees apart would otherwise differ by 0.015) and the normalised
  approach rate is ``n = (v . u / |v|) * c``. For a point target ``v . u / |v|`` alone equals
  ``cos(angle)``: it would only double the angle term and could never separate two objects on one ray.
  What separates them is whether the reach can still *stop* there, the stopping consistency ``c``:

  A minimum-jerk reach ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` has a bell-shaped speed profile
  symmetric about its midpoint, so while the hand still *accelerates* its target is at least as far ahead
  as it has come since it left rest (``remaining >= rho * travelled``), and once it *decelerates* the target
  is at most about as far (``remaining <= travelled / rho``) and at most ``(4/3) v^2 / (2 |a|)`` ahead — the
  constant-deceleration stopping distance ``v^2 / (2|a|)`` understates a min-jerk's remaining travel by at
  most that factor (``(1 - s) / (s'^2 / |s''|)`` rises from 0 at ``tau = 0.5`` towards ``2/3`` at the end).
  The interval ``[lo, hi]`` is judged at the window's mid time, where the fit's velocity and acceleration
  belong, with distances from the hand's position then (judging it "now" with a lagging acceleration
  would penalise the true target just after the speed peak); the phase counts only when ``|a|`` exceeds
  twice its noise and ``min_accel``. ``c = min(1, d / lo, hi / d)``: 1 inside, falling off outside.
  ``rho = 0.7`` leaves room for real reaches, whose speed peaks a little before mid-reach. The
  distance-normalised approach rate ``v / d`` (inverse time to contact) was rejected: it always prefers
  the nearer of two objects on one ray, whichever is the target, until the hand has stopped.

* **Hysteresis.** A sample *supports* its best candidate when it beats the runner-up by ``margin``; a new
  object becomes the intent after ``confirm`` consecutive supporting samples (0.1 s at 30 Hz), so a tie
  (two objects on one ray before the reach decelerates) commits to neither. *Arrival* also supports: the
  hand within ``contact_radius`` of an object (of its surface, when the caller gives the objects'
  half-sizes), slowed below half the movement's peak speed. The intent is then *held*: while the hand is
  within ``contact_radius`` of it (grasping, or carrying it — the held object moves with the hand, and its
  motion towards the goal is no new intent) it stays at confidence >= 0.9 and nothing else can take over;
  otherwise, without support, its confidence decays as ``exp(-dt / hold_s)`` and it is dropped after
  ``hold_s``. A hand at rest from the start yields None, and a pause or a noisy sample never flickers the
  estimate.
* **Confidence** of a supporting sample: ``score * min(1, (score - runner_up) / (3 * margin))``.

Cost: one 3x3 least-squares solve per sample plus a few (M,)-vector operations over the M objects.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scenarios.schema import IntentSpec

__all__ = ["IntentEstimate", "IntentTracker", "min_jerk", "noisy", "reach_path"]

Vec = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class IntentEstimate:
    """The object a person is judged to be going for, how sure the tracker is (0..1), the hand's speed (m/s),
    the angle (degrees) between its motion and the direction to the object, the sample time and since when."""

    object: str
    confidence: float
    speed: float
    angle_deg: float
    t: float
    since: float


@dataclass(frozen=True, slots=True)
class _Hand:
    """The hand as the window's fit has it: position now, velocity, acceleration, speed, and whether it moves."""

    p: Vec
    v: Vec
    a: Vec
    speed: float
    moving: bool


@dataclass(frozen=True, slots=True)
class _Support:
    """The object one sample supports, the confidence it gives, and the hand's angle to it (degrees)."""

    object: str
    confidence: float
    angle_deg: float


def _object_arrays(
    objects: Mapping[str, ArrayLike] | tuple[tuple[str, ...], ArrayLike], extents: ArrayLike | None,
) -> tuple[tuple[str, ...], Vec, Vec]:
    """The objects' names, positions (M, 3) and half-sizes (M, 3; zeros when not given)."""
    if isinstance(objects, tuple):
        names, pos = tuple(objects[0]), np.asarray(objects[1], dtype=np.float64).reshape(-1, 3)
    else:
        names = tuple(objects)
        pos = np.array([objects[k] for k in names], dtype=np.float64).reshape(-1, 3)
    half = np.zeros_like(pos) if extents is None else np.asarray(extents, dtype=np.float64).reshape(-1, 3)
    return names, pos, half


def noisy(hand: ArrayLike, sigma: float, rng: np.random.Generator) -> Vec:
    """The hand position(s) as a tracker observes them: isotropic Gaussian noise of ``sigma`` metres per axis."""
    h = np.asarray(hand, dtype=np.float64)
    if sigma <= 0:
        return h.copy()
    return h + rng.normal(0.0, sigma, h.shape)


def min_jerk(tau: ArrayLike) -> Vec:
    """Minimum-jerk progress ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` for normalised time ``tau`` (clipped
    to [0, 1])."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def reach_path(
    start: ArrayLike, goal: ArrayLike, tau: ArrayLike, bulge: float = 0.0, lateral: ArrayLike | None = None,
) -> Vec:
    """Hand positions (N, 3) of a minimum-jerk reach from ``start`` to ``goal`` at normalised times ``tau``, bowed
    sideways by ``bulge`` times its length at mid-reach (``4 s (1 - s)`` profile) along ``lateral`` (default:
    horizontal)."""
    p0, p1 = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    s = min_jerk(tau)[:, None]
    chord = p1 - p0
    length = float(np.linalg.norm(chord))
    path = p0 + s * chord
    if bulge and length > 0:
        if lateral is None:
            lat = np.array([-chord[1], chord[0], 0.0])
            lat = lat if np.linalg.norm(lat) > 1e-9 else np.array([1.0, 0.0, 0.0])
        else:
            lat = np.asarray(lateral, dtype=np.float64)
            lat = lat - (lat @ chord) / (length * length) * chord
        lat = lat / np.linalg.norm(lat)
        path = path + (4.0 * bulge * length) * (s * (1.0 - s)) * lat
    return path


class IntentTracker:
    """Sliding-window intent recognition for one person's hand: feed samples in time order with ``observe``."""

    def __init__(
        self,
        params: IntentSpec | None = None,
        *,
        capacity: int = 256,
        margin: float = 0.06,
        confirm: int = 3,
        hold_s: float = 0.6,
        contact_radius: float = 0.07,
        rho: float = 0.7,
        object_radius: float = 0.035,
        min_accel: float = 0.3,
        min_samples: int = 5,
        lead: float = 0.5,
    ) -> None:
        self.params = params or IntentSpec()
        self.margin = margin
        self.confirm = confirm
        self.hold_s = hold_s
        self.contact_radius = contact_radius
        self.rho = rho
        self.object_radius = object_radius
        self.min_accel = min_accel
        self.min_samples = min_samples
        self.lead = lead
        self._t = np.empty(capacity)
        self._p = np.empty((capacity, 3))
        self._n = 0
        self._cos_max = math.cos(math.radians(self.params.max_angle_deg))
        self._w = (self.params.w_approach, self.params.w_angle)
        self.reset()

    def reset(self) -> None:
        """Forget every sample and the current intent (a new person, or tracking was lost)."""
        self._n = 0
        self._sd_a = math.inf
        self._mid: tuple[Vec, Vec] = (np.zeros(3), np.zeros(3))
        self._onset: Vec | None = None
        self._moving = False
        self._peak = 0.0
        self._current: str | None = None
        self._since = 0.0
        self._conf = 0.0
        self._last_support = -math.inf
        self._pending: str | None = None
        self._pending_count = 0
        self._pending_since = 0.0

    @property
    def current(self) -> str | None:
        """The intent currently held (None when there is none)."""
        return self._current

    # ------------------------------------------------------------------ window and fit
    def _push(self, t: float, p: Vec) -> None:
        if self._n and t <= self._t[self._n - 1]:
            if t == self._t[self._n - 1]:
                self._p[self._n - 1] = p
                return
            raise ValueError(f"hand samples must arrive in time order ({t} after {self._t[self._n - 1]})")
        n, cap = self._n, len(self._t)
        start = int(np.searchsorted(self._t[:n], t - self.params.window_s, side="left"))
        if n == cap:
            start = max(start, 1)
        if start:
            keep = n - start
            self._t[:keep] = self._t[start:n]
            self._p[:keep] = self._p[start:n]
            self._n = keep
        self._t[self._n] = t
        self._p[self._n] = p
        self._n += 1

    def _fit(self) -> tuple[Vec, Vec, Vec, float, float]:
        """Least-squares quadratic over the window: (position now, velocity ``lead`` of the way from mid-window
        to now, acceleration, time from that point to now, per-axis noise sd of that velocity)."""
        n = self._n
        t = self._t[:n]
        tm = 0.5 * (t[0] + t[-1])
        x = t - tm
        X = np.stack((np.ones(n), x, 0.5 * x * x), axis=1)
        XtX = X.T @ X
        sigma = self.params.observation_noise
        if n >= 4 and (t[-1] - t[0]) > 1e-6:
            inv = np.linalg.inv(XtX)
            coef = inv @ (X.T @ self._p[:n])
            hl = self.lead * (t[-1] - tm)
            g = np.array([0.0, 1.0, hl])
            sd_v = sigma * math.sqrt(float(g @ inv @ g))
            sd_a = sigma * math.sqrt(inv[2, 2])
        else:
            coef = np.zeros((3, 3))
            coef[0] = self._p[:n].mean(axis=0)
            sd_v = sd_a = math.inf
            hl = 0.0
        c0, v, a = coef
        h = t[-1] - tm
        p_now = c0 + v * h + 0.5 * a * h * h
        self._sd_a = sd_a
        self._mid = (c0, v)
        return p_now, v + a * hl, a, h - hl, sd_v

    # ------------------------------------------------------------------ scoring
    def scores(self, p: Vec, v: Vec, a: Vec, objects: Vec, radii: Vec | None = None) -> tuple[Vec, Vec, Vec]:
        """Per-object (score in [0, 1], or -1 when not a candidate; cos of the size-discounted angle; distance)
        for hand position ``p`` now, velocity ``v`` and acceleration ``a`` (of the last fit, whose mid-window state it
        uses); ``radii`` are the objects' horizontal radii (default ``object_radius`` each)."""
        speed = float(np.linalg.norm(v))
        vhat = v / max(speed, 1e-12)
        d = objects - p
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        safe = np.maximum(dist, 1e-9)
        cos = np.clip((d @ vhat) / safe, -1.0, 1.0)
        # the hand aims at a grasp point on the object, not its centre: discount the object's angular half-width
        radius = self.object_radius if radii is None else radii
        half = np.arcsin(np.minimum(1.0, radius / safe))
        cos = np.cos(np.maximum(np.arccos(cos) - half, 0.0))
        # stopping consistency: the interval [lo, hi] of distances from the hand where a min-jerk reach can end,
        # judged at the window's mid time, where the fit's velocity and acceleration belong (no phase lag)
        p_mid, v_mid = self._mid
        s_mid = float(np.linalg.norm(v_mid))
        a_par = float(a @ v_mid) / s_mid if s_mid > 1e-9 else 0.0
        travelled = float(np.linalg.norm(p_mid - self._onset)) if self._onset is not None else 0.0
        eps = max(2.0 * self._sd_a, self.min_accel)
        lo, hi = 0.0, math.inf
        if a_par > eps:
            lo = self.rho * travelled
        elif a_par < -eps:
            hi = (4.0 / 3.0) * s_mid * s_mid / (2.0 * -a_par)
            if travelled > 0:
                hi = min(hi, travelled / self.rho)
        c = np.ones_like(dist)
        if lo > 0 or math.isfinite(hi):
            dm = np.sqrt(np.einsum("ij,ij->i", objects - p_mid, objects - p_mid))
            if lo > 0:
                c = np.minimum(c, dm / lo)
            if math.isfinite(hi):
                c = np.minimum(c, max(hi, 1e-6) / np.maximum(dm, 1e-9))
        wa, wg = self._w
        total = wa + wg if wa + wg > 0 else 1.0
        # the angle term is cos(angle) rescaled over the admissible cone, so ``margin`` means the same for any max angle
        cone = (cos - self._cos_max) / (1.0 - self._cos_max)
        score = (wa * cos * c + wg * cone) / total
        ok = cos > self._cos_max
        return np.where(ok, score, -1.0), cos, dist

    # ------------------------------------------------------------------ observing
    def observe(
        self, t: float, hand: ArrayLike, objects: Mapping[str, ArrayLike] | tuple[tuple[str, ...], ArrayLike],
        extents: ArrayLike | None = None,
    ) -> IntentEstimate | None:
        """Take one hand sample at time ``t`` with the objects' current positions (a mapping name -> (3,), or
        ``(names, (M, 3) array)``) and optionally their half-sizes ``extents`` (M, 3): then contact and arrival are
        judged from the object's surface, not its centre (a hand grasps a tall object well above its centre).
        Returns the intent held after it, or None."""
        names, pos, half = _object_arrays(objects, extents)
        self._push(float(t), np.asarray(hand, dtype=np.float64).reshape(3))
        if self._n < self.min_samples:
            if self._onset is None:
                self._onset = self._p[: self._n].mean(axis=0)
            return None
        h = self._motion()
        index = {k: i for i, k in enumerate(names)}
        gap = np.linalg.norm(np.maximum(np.abs(pos - h.p) - half, 0.0), axis=1) if len(names) else np.zeros(0)
        cur_i = index.get(self._current) if self._current is not None else None
        # a held object in reach is being grasped or carried: nothing else can become the intent meanwhile
        in_contact = cur_i is not None and float(gap[cur_i]) <= self.contact_radius
        support = None if in_contact or not len(names) else self._support(h, names, pos, half, gap)
        self._confirm(t, support)
        self._hold(t, index, in_contact)
        if self._current is None:
            return None
        angle = support.angle_deg if support is not None else 0.0
        if support is None or support.object != self._current:
            angle = self._angle_to(pos[index[self._current]] - h.p, h, angle)
        return self._estimate(t, self._current, h.speed, angle)

    def _motion(self) -> _Hand:
        """Fit the window, and follow whether the hand moves, where its reach began and the movement's peak speed."""
        p, v, a, _, sd_v = self._fit()
        speed = float(np.linalg.norm(v))
        moving = speed > max(self.params.min_speed, 4.0 * sd_v)
        if not moving:
            self._onset = self._mid[0]  # the reach's start is the last place the hand rested
        elif not self._moving:
            self._peak = 0.0  # a new movement
        self._moving = moving
        self._peak = max(self._peak, speed) if moving else self._peak
        return _Hand(p, v, a, speed, moving)

    def _support(self, h: _Hand, names: tuple[str, ...], pos: Vec, half: Vec, gap: Vec) -> _Support | None:
        """The object this sample supports, if any: the one the hand arrived at, else the best-scored candidate
        when it beats the runner-up by ``margin``."""
        k = int(np.argmin(gap))
        if gap[k] <= self.contact_radius and self._peak > 0 and h.speed < 0.5 * self._peak:
            # arrival: the hand slowed down at an object after moving; that is the strongest evidence there is
            return _Support(names[k], 0.9, 0.0)
        if not h.moving:
            return None
        radii = np.maximum(self.object_radius, half[:, :2].max(axis=1))
        score, cos, _ = self.scores(h.p, h.v, h.a, pos, radii)
        if len(score) > 1:
            top2 = np.argpartition(-score, 1)[:2]
            i, j = (top2[0], top2[1]) if score[top2[0]] >= score[top2[1]] else (top2[1], top2[0])
            second = max(float(score[j]), 0.0)
        else:
            i, second = 0, 0.0
        best = float(score[i])
        if best > 0 and best - second >= self.margin:
            angle = math.degrees(math.acos(min(1.0, float(cos[i]))))
            return _Support(names[i], best * min(1.0, (best - second) / (3.0 * self.margin)), angle)
        return None

    def _confirm(self, t: float, support: _Support | None) -> None:
        """Hysteresis: support keeps the current intent up; another object takes over after ``confirm`` samples
        in a row support it."""
        if support is None:
            self._pending, self._pending_count = None, 0
            return
        winner, conf = support.object, support.confidence
        if winner == self._current:
            self._conf = conf
            self._last_support = t
            self._pending, self._pending_count = None, 0
            return
        if winner == self._pending:
            self._pending_count += 1
        else:
            self._pending, self._pending_count, self._pending_since = winner, 1, t
        if self._pending_count >= self.confirm:
            self._current, self._since = winner, self._pending_since
            self._conf, self._last_support = conf, t
            self._pending, self._pending_count = None, 0

    def _hold(self, t: float, index: Mapping[str, int], in_contact: bool) -> None:
        """Keep the intent while the hand is on its object; drop it when the object is gone or after ``hold_s``
        without support."""
        if self._current is not None and self._current not in index:
            self._current = None
        if self._current is not None and in_contact:
            self._last_support = t
            self._conf = max(self._conf, 0.9)
        if self._current is not None and t - self._last_support > self.hold_s:
            self._current = None

    @staticmethod
    def _angle_to(direction: Vec, h: _Hand, otherwise: float) -> float:
        """Degrees between the hand's motion and ``direction``; ``otherwise`` when either is too short to say."""
        dn = float(np.linalg.norm(direction))
        if dn > 1e-9 and h.speed > 1e-9:
            return math.degrees(math.acos(max(-1.0, min(1.0, float(direction @ h.v) / (dn * h.speed)))))
        return otherwise

    def _estimate(self, t: float, obj: str, speed: float, angle: float) -> IntentEstimate:
        decay = math.exp(-max(0.0, t - self._last_support) / self.hold_s)
        return IntentEstimate(obj, float(min(1.0, max(0.0, self._conf * decay))), speed, angle, float(t), self._since)
