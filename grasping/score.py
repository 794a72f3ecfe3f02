"""One object's grasp score for one robot: candidates, quality, then the reachability and orientation filters.

``score_object`` is the whole grasp pipeline on one crop (arrays in, a ``GraspResult`` out). The score is that
of the BEST candidate passing both filters: candidates are visited in order of quality and the first to pass
both wins, so a high-quality grasp the robot cannot take never hides a slightly worse one it can.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bus.messages import ObjectGrasp, Pose
from grasping.candidates import HandModel, centre_on_chord, generate_candidates, surface_cloud
from grasping.filters import ArmReach, orientation_ok
from grasping.hands import hand_for
from grasping.quality import grasp_quality
from grasping.sight import View
from scenarios.schema import GripperSpec
from world.geometry import frame_quat, quat_to_matrix

Floats = NDArray[np.float64]
Mask = NDArray[np.bool_]

UP = np.array([0.0, 0.0, 1.0])
SAME_POSITION = 0.01
SAME_APPROACH_COS = 0.94


@dataclass(frozen=True)
class ScoringParams:
    """Knobs of the pipeline: evaluation cloud size, surface samples x approach angles, IK budget per object."""

    max_points: int = 1000
    num_samples: int = 80
    max_samples: int = 200
    sample_budget: int = 80_000
    num_approaches: int = 8
    max_ik_checks: int = 8

    def samples_for(self, points: int) -> int:
        """Surface samples for a cloud of ``points``: ``num_samples`` at least, more for sparse clouds (keeping
        samples x points, which sets the cost, within ``sample_budget``), at most ``max_samples``."""
        return int(min(self.max_samples, max(self.num_samples, self.sample_budget // max(points, 1))))


@dataclass(frozen=True)
class TopCandidates:
    """The best few candidates on quality (world frame, best first, as the filters left them) with their chord
    widths: kept only when ``score_object`` is asked to (a run's recording draws them)."""

    positions: Floats
    rotations: Floats
    scores: Floats
    widths: Floats


@dataclass
class GraspResult:
    """What the pipeline concluded about one object: filtered and raw scores, their grasps (world frame) and why."""

    score: float
    raw_score: float
    grasp: Pose | None
    raw_grasp: Pose | None
    candidates: int
    reachable: bool
    orientation_ok: bool
    ik_checks: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)
    top: TopCandidates | None = None

    def message(self, name: str, position: tuple[float, float, float] | None = None) -> ObjectGrasp:
        return ObjectGrasp(
            object=name, score=round(self.score, 3), raw_score=round(self.raw_score, 3), grasp=self.grasp,
            candidates=self.candidates, reachable=self.reachable, orientation_ok=self.orientation_ok,
            position=position,
        )


def _pose(position: Floats, rotation: Floats) -> Pose:
    pos = (float(position[0]), float(position[1]), float(position[2]))
    return Pose(position=pos, orientation=frame_quat(rotation[:, 0], rotation[:, 1], rotation[:, 2]))


def _frame(base: Pose | None) -> tuple[Floats, Floats]:
    if base is None:
        return np.eye(3), np.zeros(3)
    return quat_to_matrix(base.orientation), np.asarray(base.position, dtype=float)


def _like_any(positions: Floats, approaches: Floats, refused: list[tuple[Floats, Floats]]) -> Mask:
    """Which grasps (Kx3 positions, Kx3 approach axes) lie within ``SAME_POSITION`` and ``SAME_APPROACH_COS`` of
    a refused one: the planner would refuse them too, so they are not asked about."""
    if not refused:
        return np.zeros(len(positions), dtype=bool)
    at = np.array([r[0] for r in refused])
    approach = np.array([r[1] for r in refused])
    near = np.linalg.norm(positions[:, None, :] - at[None], axis=2) < SAME_POSITION
    return (near & (approaches @ approach.T > SAME_APPROACH_COS)).any(axis=1)


def _centred(cloud_w: Floats, position: Floats, rotation: Floats, reach: ArmReach, hand: HandModel) -> Floats:
    """The candidate's centre moved (horizontally) so that the grasp the arm executes (``reach.executed``)
    is centred on the object's chord across its own closing axis (``centre_on_chord``)."""
    ep, er = reach.executed(position[None], rotation[None])
    if np.allclose(er[0], rotation) and np.allclose(ep[0], position):
        return position  # executed as perceived: its candidate was centred across this very axis
    shift = centre_on_chord(cloud_w, ep[0], er[0], hand) - ep[0]
    shift[2] = 0.0
    return position + shift


@dataclass
class _Ranked:
    """The candidates of positive quality in the world frame, best first, with what the cheap filters say of each.
    Positions and rotations are updated in place as the reachability filter centres and plans them."""

    scores: Floats
    positions: Floats
    rotations: Floats
    order: NDArray[np.intp]
    oriented: Mask
    plausible: Mask

    @property
    def raw(self) -> int:
        """The best candidate on quality alone."""
        return int(self.order[0])


def _rank(
    scores: Floats, centres: Floats, rotations: Floats, rb: Floats, tb: Floats, gripper: GripperSpec,
    reach: ArmReach | None,
) -> _Ranked:
    rot_w = np.einsum("ij,kjl->kil", rb, rotations)
    pos_w = centres @ rb.T + tb
    order = np.argsort(-scores, kind="stable")
    plausible = reach.within_reach(pos_w, rot_w) if reach is not None else np.ones(len(order), dtype=bool)
    return _Ranked(scores, pos_w, rot_w, order, orientation_ok(rot_w, gripper), plausible)


def _first_oriented(ranked: _Ranked) -> int | None:
    """Without a reachability filter: the best candidate the gripper's orientation allows."""
    return next((int(i) for i in ranked.order if ranked.oriented[i]), None)


def _first_planned(
    ranked: _Ranked, reach: ArmReach, cloud_w: Floats, hand: HandModel, max_checks: int,
) -> tuple[int | None, int]:
    """The best candidate, in order of quality, that is oriented, plausibly in reach, and which the arm's planner
    plans (centred on the object's chord first, and moved to the grasp as planned); and the IK checks made. At most
    ``max_checks`` are made, none for a grasp like one the planner refused (this frame or before)."""
    pos_w, rot_w = ranked.positions, ranked.rotations
    refused = list(reach.refused())  # this frame's refusals are added to a copy
    known = _like_any(pos_w, rot_w[:, :, 2], refused)
    checks = 0
    for i in ranked.order:
        if not ranked.oriented[i] or not ranked.plausible[i]:
            continue
        if checks >= max_checks:
            break
        pos_w[i] = _centred(cloud_w, pos_w[i], rot_w[i], reach, hand)
        if known[i] or _like_any(pos_w[i:i + 1], rot_w[i:i + 1, :, 2], refused[len(refused) - checks:])[0]:
            continue
        checks += 1
        chosen = reach.planned(pos_w[i], rot_w[i])
        if chosen is not None:
            pos_w[i], rot_w[i] = chosen
            return int(i), checks
        refused.append((pos_w[i], rot_w[i, :, 2]))
    return None, checks


def score_object(
    crop_points: ArrayLike,
    obstacle_points: ArrayLike | None,
    table_z: float | None,
    gripper: GripperSpec,
    reach: ArmReach | None,
    rng: np.random.Generator,
    base: Pose | None = None,
    params: ScoringParams = ScoringParams(),
    keep: int = 0,
    hand: HandModel | None = None,
    view: View | None = None,
) -> GraspResult:
    """Score one object crop (Nx3, in the frame whose world pose is ``base``; world if None) for a gripper.

    ``obstacle_points`` are other bodies' points and ``table_z`` the table height, both in the crop's frame.
    Without ``reach`` the reachability filter passes everything (pure geometry and orientation). ``keep``: how
    many of the best candidates the result keeps (``GraspResult.top``; none by default). ``hand``: the
    gripper's hand model (``grasping.hands.hand_for``; the panda's by default). ``view``: the camera's view of the
    object, in the crop's frame, for an object scored on what it saw (``grasping.sight``); None where the crop is
    taken as the whole object (completed by symmetry, or sampled all round).
    """
    t0 = time.perf_counter()
    rb, tb = _frame(base)
    up = rb.T @ UP
    hand = hand or hand_for(gripper)
    cloud = surface_cloud(np.asarray(crop_points, dtype=float).reshape(-1, 3), params.max_points)
    t1 = time.perf_counter()
    obstacles = None if obstacle_points is None else np.asarray(obstacle_points, dtype=float).reshape(-1, 3)
    sight_line = None if view is None else cloud.centroid - view.camera
    cands = generate_candidates(
        cloud, hand, rng, obstacles, table_z, params.samples_for(len(cloud)), params.num_approaches, up, sight_line,
    )
    t2 = time.perf_counter()
    quality = grasp_quality(cands, cloud, hand, view=view)
    t3 = time.perf_counter()
    timings = {"normals": (t1 - t0) * 1e3, "candidates": (t2 - t1) * 1e3, "quality": (t3 - t2) * 1e3}

    positive = np.flatnonzero(quality.scores > 0)
    if len(positive) == 0:
        timings["filters"] = 0.0
        return GraspResult(0.0, 0.0, None, None, 0, False, False, 0, timings)
    ranked = _rank(quality.scores[positive], cands.centres[positive], cands.rotations[positive], rb, tb, gripper,
                   reach)
    raw = ranked.raw
    if reach is None:
        best, reachable, checks = _first_oriented(ranked), True, 0
    else:
        best, checks = _first_planned(ranked, reach, cloud.points @ rb.T + tb, hand, params.max_ik_checks)
        reachable = best is not None
        if best is None and not ranked.oriented.any() and ranked.plausible[raw]:
            checks += 1  # no grasp the gripper may take: is the object in reach at all?
            reachable = reach.reachable(ranked.positions[raw], ranked.rotations[raw])
    timings["filters"] = (time.perf_counter() - t3) * 1e3

    pos_w, rot_w, scores = ranked.positions, ranked.rotations, ranked.scores
    top = None
    if keep > 0:
        first, widths = ranked.order[:keep], cands.widths[positive]
        top = TopCandidates(pos_w[first].copy(), rot_w[first].copy(), scores[first].copy(), widths[first].copy())
    return GraspResult(
        score=float(scores[best]) if best is not None else 0.0,
        raw_score=float(scores[raw]),
        grasp=_pose(pos_w[best], rot_w[best]) if best is not None else None,
        raw_grasp=_pose(pos_w[raw], rot_w[raw]),
        candidates=len(positive),
        reachable=reachable,
        orientation_ok=bool(ranked.oriented.any()),
        ik_checks=checks,
        timings_ms=timings,
        top=top,
    )
