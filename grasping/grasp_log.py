"""A grasp module's part of the run's rerun recording: what its head camera saw and what each scoring pass found.

Per pass, for each object the pass scored (``GraspScorer.passed``; objects whose kept result was republished are
not drawn again): its crop's points (world frame, subsampled), its best few candidates as gripper outlines coloured
by score (red 0 to green 100), the grasp the module published (thicker, blue), and, when its score is 0, a text line
naming the filter that zeroed it. Every object's filtered (published) and raw score go in as series at every
message the module publishes, a still world's republished ones included: rerun joins a series' points by straight
lines, so without them a score that held for a minute and then dropped would plot as a slow slope. Camera images go
in at most ``IMAGE_HZ_WALL`` a wall second, at half resolution (see ``IMAGE_HZ_WALL`` for the cost).

Nothing here is built when the recording is off: the module creates a ``GraspLog`` only for a recording that is on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from bus.messages import CameraHeader, GraspScores, ObjectGrasp
from bus.recording import Recording, camera_image, crop_cloud, grasp_candidates, grasp_log, grasp_score, published_grasp
from grasping.candidates import HandModel
from grasping.score import GraspResult
from perception.crops import Crop
from scenarios.schema import GripperSpec
from world.geometry import quat_to_matrix

TOP_CANDIDATES = 5  # candidates drawn per object (``score_object``'s ``keep``)
CLOUD_POINTS = 500  # at most this many of a crop's points are logged
# Measured (pr2's view of multi-robot-1, 320x240 frames, CPU time, file sink): one image set (depth and segmentation
# at half resolution) costs 0.9 ms to log; one pass that scored all 7 objects 7-9 ms (about 35 log calls of 0.1 ms
# each, rerun's per-call cost, whatever the size), of which 1.4-1.8 ms were the 14 score series, now held and sent in
# batches (``Recording.later``); a pass scoring all 7 takes 700 ms, so the grasp module's logging is about 1
# % of its CPU. Half resolution is a quarter of the bytes for a picture the viewer shows a few hundred pixels wide,
# and 2 a wall second shows every motion an arm makes (a pick takes seconds) while bounding the image traffic of a
# world that runs faster than the clock.
IMAGE_HZ_WALL = 2.0
IMAGE_STRIDE = 2  # every second row and column
CANDIDATE_RADIUS = 0.0008  # m: line thickness of a candidate's outline
PUBLISHED_RADIUS = 0.002
PUBLISHED_COLOUR = (40, 120, 255)
STEM = 0.06  # m: the outline's line back from the palm along the approach, showing which way the hand comes in


@dataclass(frozen=True)
class Scored:
    """What one scoring pass did with one object: ``status`` placed or held (not scored), unseen (too few points),
    hidden (its better view's result kept) or scored; its crop (if seen) and the pipeline's result (if scored)."""

    status: str
    crop: Crop | None = None
    result: GraspResult | None = None


def score_colour(scores: np.ndarray) -> np.ndarray:
    """RGB (Kx3 uint8) from red at score 0 to green at 100."""
    c = np.clip(np.asarray(scores, dtype=float) / 100.0, 0.0, 1.0)
    return np.stack([255.0 * (1.0 - c), 255.0 * c, np.zeros_like(c)], axis=1).astype(np.uint8)


def gripper_outlines(hand: HandModel, positions: np.ndarray, rotations: np.ndarray, openings: np.ndarray) -> np.ndarray:
    """Per grasp (Kx3 world positions, Kx3x3 rotations with columns x, y = closing, z = approach; K openings) one
    line strip of 7 points in the world frame (Kx7x3): one finger from its tip (``fingertip`` beyond the grasp
    centre along the approach) to the palm, a stem ``STEM`` back from the palm's middle, and the other finger."""
    w = np.asarray(openings, dtype=float) / 2.0
    tip, palm = hand.fingertip, -hand.palm_front
    local = np.zeros((len(w), 7, 3))
    local[:, :, 1] = np.stack([w, w, 0 * w, 0 * w, 0 * w, -w, -w], axis=1)
    local[:, :, 2] = [tip, palm, palm, palm - STEM, palm, palm, tip]
    return np.asarray(positions, dtype=float)[:, None, :] + np.einsum("kij,kpj->kpi", rotations, local)


def zeroed_by(scored: Scored, published: ObjectGrasp, gripper: GripperSpec) -> str | None:
    """Why the object's published score is 0, as ``filter: reason`` (None if it is not 0)."""
    if published.score > 0:
        return None
    seen = len(scored.crop.points) if scored.crop is not None else 0
    result = scored.result
    if scored.status == "placed":
        return "placed: at its goal, not scored"
    if scored.status == "no station":
        return "reachability: no station around the table reaches it and its goal"
    if scored.status == "payload":
        return "payload: heavier than the arm's payload, not scored"
    if scored.status == "held":
        return "held: up in a hand, not scored"
    if scored.status == "unseen":
        return f"unseen: {seen} of its points in view, too few to score"
    if scored.status == "hidden" or result is None:
        return f"hidden: {seen} of its points in view, much fewer than its best view; that view's result (0) kept"
    if result.raw_score <= 0:
        return f"quality: no candidate the jaws fit ({seen} points)"
    if result.score > 0:
        return f"smoothing: scored {result.score:.0f} but the median of its last frames is 0"
    if not result.orientation_ok:
        reach = "reachable" if result.reachable else "not reachable either"
        return (f"orientation: no candidate within {gripper.max_tilt_deg:.0f} deg of {gripper.orientation} "
                f"(best raw {result.raw_score:.0f}, {reach})")
    return (f"reachability: the arm's planner takes no oriented candidate through to its goal ({result.ik_checks} "
            f"asked this frame, best raw {result.raw_score:.0f})")


class GraspLog:
    """One grasp module's logging into an ``on`` recording (safe from the worker thread that scores)."""

    def __init__(self, recording: Recording, robot: str, gripper: GripperSpec, hand: HandModel) -> None:
        assert recording.on, "a GraspLog is for a recording that is on"
        self.recording = recording
        self.ra = recording.archetypes
        self.robot = robot
        self.gripper = gripper
        self.hand = hand
        self.image_wall = -math.inf  # when images were last logged (monotonic s)
        self.labelled = False  # whether the segmentation's labels went in
        self.zeroed: dict[str, str | None] = {}  # each object's filter last logged as zeroing it

    def images(self, header: CameraHeader, depth: np.ndarray, seg: np.ndarray) -> bool:
        """Log a frame's depth and segmentation at half resolution, unless one went in under 1/``IMAGE_HZ_WALL``
        wall seconds ago; whether it was. The simulated head camera renders no colour (TinyRenderer's RGB is
        not taken), so there is none to log. Segmentation classes are body id + 1 (0: nothing), labelled."""
        now = time.monotonic()
        if now - self.image_wall < 1.0 / IMAGE_HZ_WALL:
            return False
        self.image_wall = now
        ra, rec, s = self.ra, self.recording, IMAGE_STRIDE
        path = camera_image(self.robot, "segmentation")
        if not self.labelled:
            self.labelled = True
            rec.log(path, ra.AnnotationContext([(int(b) + 1, name) for b, name in header.labels.items()]),
                    static=True)
        rec.log(camera_image(self.robot, "depth"), ra.DepthImage(depth[::s, ::s], meter=1.0), sim_s=header.sim_time)
        rec.log(path, ra.SegmentationImage((seg[::s, ::s] + 1).astype(np.uint16)), sim_s=header.sim_time)
        return True

    def series(self, scores: GraspScores) -> None:
        """Every object's filtered (published) and raw score at the message's simulated time."""
        for name, g in scores.objects.items():  # held, sent in batches (``Recording.later``)
            self.recording.later(grasp_score(self.robot, name, "filtered"), "scalar", (g.score,), scores.sim_time)
            self.recording.later(grasp_score(self.robot, name, "raw"), "scalar", (g.raw_score,), scores.sim_time)

    def scored(self, passed: Mapping[str, Scored], scores: GraspScores) -> None:
        """One scoring pass: the series, and per object it scored its crop, candidates, grasp and zeroing filter."""
        self.series(scores)
        for name, scored in passed.items():
            published = scores.objects.get(name)
            if published is not None:
                self._object(name, scored, published, scores.sim_time)

    def _object(self, name: str, scored: Scored, published: ObjectGrasp, sim_s: float) -> None:
        ra, rec, robot = self.ra, self.recording, self.robot
        crop, result = scored.crop, scored.result
        if crop is None:  # placed, held or out of view: what was drawn of it is no longer so
            for path in (crop_cloud(robot, name), grasp_candidates(robot, name), published_grasp(robot, name)):
                rec.log(path, ra.Clear(), sim_s=sim_s)
        else:
            step = max(1, math.ceil(len(crop.points) / CLOUD_POINTS))
            rec.log(crop_cloud(robot, name), ra.Points3D(crop.to_world(crop.points[::step]), radii=0.002),
                    sim_s=sim_s)
        top = result.top if result is not None else None
        if top is not None and len(top.scores) > 0:
            opening = np.minimum(top.widths + 2.0 * self.hand.width_margin, self.hand.max_opening)
            strips = gripper_outlines(self.hand, top.positions, top.rotations, opening)
            rec.log(grasp_candidates(robot, name),
                    ra.LineStrips3D(strips, colors=score_colour(top.scores), radii=CANDIDATE_RADIUS), sim_s=sim_s)
        elif crop is not None:
            rec.log(grasp_candidates(robot, name), ra.Clear(), sim_s=sim_s)
        grasp = published.grasp if published.score > 0 else None
        if grasp is not None:
            strips = gripper_outlines(self.hand, np.asarray([grasp.position]),  # jaws open, as the hand comes in
                                      quat_to_matrix(grasp.orientation)[None], np.array([self.hand.max_opening]))
            rec.log(published_grasp(robot, name),
                    ra.LineStrips3D(strips, colors=PUBLISHED_COLOUR, radii=PUBLISHED_RADIUS), sim_s=sim_s)
        elif crop is not None:
            rec.log(published_grasp(robot, name), ra.Clear(), sim_s=sim_s)
        reason = zeroed_by(scored, published, self.gripper)
        which = reason.split(":", 1)[0] if reason is not None else None
        if which is not None and which != self.zeroed.get(name):  # once per zeroing, not at every frame it lasts
            rec.text(grasp_log(robot), f"{name}: {reason}", sim_s=sim_s)
        self.zeroed[name] = which
