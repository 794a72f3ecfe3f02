"""The grasp-module process of one robot: its head-camera frames in, per-object filtered grasp scores out.

In simulation the module renders its robot's head camera itself (``HeadCamera``, from the world's states:
``world.mirror``) whenever it is ready for a frame, at most ``hz`` frames per simulated second, and not at all while
nothing has moved since its last frame, nor while nothing a score depends on has (``GraspScorer.frame_needed``,
from the world state): its scores are then republished for the newer time, which is what the world paces simulated
time by (``world.pacing``). With ``camera="bus"`` it takes frames from ``keys.camera``
instead (a real camera; frames that arrive while one is being scored are dropped, the newest kept).
For each frame it builds the cloud, detects and crops every object (``perception``), completes each single-view crop of
a symmetric object by a half turn (any other is scored on what the camera saw, ``grasping.sight``), scores it with
``grasping.score`` (this robot's gripper and IK reachability) and publishes ``GraspScores`` on
``keys.grasp_scores(robot)``; objects not seen, or held up in the air by an arm according to the world state, score
0 with no grasp. Scoring runs in a worker thread so the bus stays responsive. With the
run's recording on, each frame and scoring pass also go into it (``grasping.grasp_log``), logged in the worker
once the pass's scores are handed back for publishing.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from bus.config import BusConfig
from bus.lifecycle import Shell
from bus.messages import CameraHeader, GraspScores, ObjectGrasp, Pose, WorldState, decode_frame
from bus.recording import Recording
from bus.session import Bus
from grasping.candidates import complete_by_half_turn
from grasping.filters import Delivery, Reachability, within_payload
from grasping.grasp_log import TOP_CANDIDATES, GraspLog, Scored
from grasping.hands import hand_for
from grasping.nominal import box_orientation
from grasping.rescoring import Reach, Rescoring, Surroundings
from grasping.score import GraspResult, ScoringParams, score_object
from grasping.sight import View, pixel_pitch
from perception.cloud import SensorNoise, depth_to_points
from perception.crops import Crop, ObjectCrops
from perception.detect import detect_objects, visible_pixels
from scenarios.goals import at_goal, lifted, rest_height, upright
from scenarios.schema import CameraSpec, Scenario
from world.arms import MODELS, arm_model
from world.geometry import quat_to_matrix, stand_up, transform
from world.ik import IKSolver
from world.mirror import STILL, SceneMirror, depth_noise, view_change
from world.mobile import Stations
from world.pacing import max_frame_period

log = logging.getLogger("hrteam.grasp")

MIN_CROP_POINTS = 30
# A resting object seen with fewer points than this share of its best view since it last moved is (partly)
# hidden, by an arm most often: its half-turn completion is then off by centimetres, so the grasp found in the
# better view is kept (re-checked against the arm's planner as the table stands now) instead. An arm parked
# above its last goal hides 15-40 % of a neighbour (measured), enough to put a grasp 2 cm off its centre.
OCCLUDED = 0.85
TURNED_COS = math.cos(math.radians(15.0))  # an object tilted further than this since its best view has moved


@dataclass
class Frame:
    """One decoded camera frame."""

    header: CameraHeader
    depth: np.ndarray
    seg: np.ndarray


def table_height(crop: Crop) -> float:
    """The table's height under the crop's centre, in the crop's (robot base) frame: its fitted plane, else 0
    (the base frame's origin is the arm's mount on the table top)."""
    if crop.table is None or abs(crop.table[2]) < 0.5:
        return 0.0
    a, b, c, d = (float(v) for v in crop.table)
    return -(d + a * float(crop.centre[0]) + b * float(crop.centre[1])) / c


SMOOTHING_FRAMES = 3
MOVED = 0.03


class GraspScorer:
    """Pure per-frame work of one robot's grasp module: frame (+ latest world state) -> ``GraspScores``."""

    def __init__(
        self, scenario: Scenario, robot: str, reach: Reachability | None, seed: int = 0,
        params: ScoringParams = ScoringParams(), complete: bool = True, skip_placed: bool = True,
    ) -> None:
        self.scenario = scenario
        self.skip_placed = skip_placed  # objects at their goals score 0 unscored (``_placed``)
        self.robot = robot
        self.gripper = scenario.robot(robot).gripper
        self.hand = hand_for(self.gripper, scenario.robot(robot).model)
        self.payload_kg = arm_model(scenario.robot(robot).model).payload_kg
        # a mobile manipulator judges each object from the station its base would drive to for it
        self.stations = Stations(scenario, robot) if MODELS[scenario.robot(robot).model].mobile is not None else None
        self.stood: dict[str, float | None] = {}  # object -> the station (arc length) it was last scored from
        self.standing: dict[str, float | None] = {}  # object -> its station in the world state now
        self.base_of: dict[str, tuple[float, float, float]] = {}  # object -> the arm base judged from (x, y, yaw)
        self.reach = reach
        self.params = params
        self.complete = complete
        self.rng = np.random.default_rng(seed)
        sizes = {n: 0.5 * float(np.linalg.norm(s.size)) for n, s in scenario.objects.items()}
        self.crops = ObjectCrops(sizes=sizes, seed=seed)
        self.seq = 0
        self.history: dict[str, deque[ObjectGrasp]] = {}
        # object -> (points in its best view, where it stood, its up axis)
        self.views: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
        self.last: dict[str, ObjectGrasp] = {}
        bx, by, _ = scenario.robot(robot).base
        shoulder = self.reach.shoulder if self.reach is not None else np.array([bx, by, scenario.world.table_top])
        self.rescoring = Rescoring(
            reach={n: Reach(sizes[n], np.array([s.goal[0], s.goal[1], rest_height(scenario, n)]), shoulder)
                   for n, s in scenario.objects.items()},
            radii=sizes,
        )
        self.kept: dict[str, ObjectGrasp] = {}  # each object's result as last scored (what ``Rescoring`` keeps)
        self.layouts: dict[str, tuple[int, ...]] = {}  # the planner's obstacle layout each was last checked in
        self.skipped = 0  # objects whose kept result was published instead of scoring them again
        self.own: dict[str, float] = {}  # each object's score in the frame last scored, before smoothing
        self.statuses: tuple[set[str], set[str]] = (set(), set())  # (held, placed) as last scored
        self.world_scored: WorldState | None = None  # the world state of the last frame scored
        # for a run's recording (``grasping.grasp_log``): the best candidates each result keeps (0: none), and what
        # the last pass did with each object it scored (kept only when ``keep``)
        self.keep = 0
        self.passed: dict[str, Scored] = {}

    def _note(self, name: str, status: str, crop: Crop | None = None, result: GraspResult | None = None) -> None:
        if self.keep:
            self.passed[name] = Scored(status, crop, result)

    def smoothed(self, name: str, latest: ObjectGrasp) -> ObjectGrasp:
        """The median filtered score of the object's last few frames (single noisy frames flip marginal grasps),
        with the newest grasp pose that scored; history restarts when the object has moved."""
        hist = self.history.setdefault(name, deque(maxlen=SMOOTHING_FRAMES))
        if hist and (latest.position is None or hist[-1].position is None
                     or float(np.linalg.norm(np.subtract(latest.position, hist[-1].position))) > MOVED):
            hist.clear()
        hist.append(latest)
        score = float(np.median([g.score for g in hist]))
        if score <= 0:
            return latest.model_copy(update={"score": 0.0})
        best = next((g for g in reversed(hist) if g.score > 0 and g.grasp is not None), latest)
        return best.model_copy(update={"score": score})

    def _delivery(self, name: str, centre: np.ndarray, world: WorldState | None) -> Delivery | None:
        """The reachability filter for this object: its grasp as executed, and its placement at the goal."""
        if self.reach is None:
            return None
        spec = self.scenario.objects[name]
        top = self.scenario.world.table_top
        rest = rest_height(self.scenario, name)
        pose = world.objects.get(name) if world is not None else None
        if pose is not None:
            centre = np.asarray(pose.position, dtype=float)  # as the arm will hold it: the world's pose, not the crop's
        square = box_orientation(spec, pose.orientation) if pose is not None else None
        lying = pose is not None and not upright(self.scenario, name, pose.orientation)
        return Delivery(
            self.reach, self.gripper, self.base_of.get(name, self.scenario.robot(self.robot).base), top, centre,
            (spec.goal[0], spec.goal[1], rest), square, name,
            stand_up(pose.orientation) if pose is not None and lying else None,
        )

    def _hidden(self, name: str, points: int, centre: np.ndarray | None, world: WorldState | None) -> bool:
        """Whether this view of a resting object (``points`` of it seen, maybe none) is much poorer than its best
        since it last moved (see ``OCCLUDED``); records the view otherwise. Where the object stands comes from the
        world state if there is one, else from its crop."""
        pose = world.objects.get(name) if world is not None else None
        here = np.asarray(pose.position, dtype=float) if pose is not None else centre
        if here is None:
            return False
        up = quat_to_matrix(pose.orientation)[:, 2] if pose is not None else np.array([0.0, 0.0, 1.0])
        best = self.views.get(name)
        if (best is None or float(np.linalg.norm(here - best[1])) > MOVED or float(up @ best[2]) < TURNED_COS
                or points >= best[0]):
            self.views[name] = (points, here, up)
            return False
        return points < OCCLUDED * best[0] and name in self.last

    def _kept(self, name: str, world: WorldState | None) -> ObjectGrasp:
        """The grasp found in the object's better view, if the arm's planner still plans it; else score 0."""
        return self._kept_result(self.last[name], name, world)

    def _kept_result(self, kept: ObjectGrasp, name: str, world: WorldState | None) -> ObjectGrasp:
        """``kept`` if the arm's planner still plans its grasp as the table stands now; else score 0."""
        where = kept.position if kept.position is not None else kept.grasp.position if kept.grasp is not None else None
        delivery = self._delivery(name, np.asarray(where, dtype=float), world) if where is not None else None
        if kept.grasp is None or kept.score <= 0 or delivery is None:
            return kept
        if delivery.planned(kept.grasp.position, quat_to_matrix(kept.grasp.orientation)) is None:
            return kept.model_copy(update={"score": 0.0, "grasp": None, "reachable": False})
        return kept

    def _held(self, world: WorldState | None) -> set[str]:
        if world is None:
            return set()
        return {
            name for name, pose in world.objects.items()
            if name in self.scenario.objects and lifted(self.scenario, name, pose.position[2])
        }

    def _placed(self, world: WorldState | None) -> set[str]:
        """Objects standing at their goals: nobody sets out for them, so they cost no scoring (score 0) until
        they leave it, knocked off or tipped over."""
        if world is None or not self.skip_placed:
            return set()
        return {
            name for name, pose in world.objects.items()
            if name in self.scenario.objects and at_goal(self.scenario, name, pose.position, pose.orientation)
        }

    def _surroundings(self, name: str, world: WorldState, pixels: Mapping[str, int]) -> Surroundings | None:
        """What ``name``'s score depends on in this frame (``grasping.rescoring``), None if the world has not it."""
        pose = world.objects.get(name)
        if pose is None:
            return None
        others = {n: np.asarray(o.position, dtype=float) for n, o in world.objects.items()
                  if n != name and n in self.scenario.objects}
        placed = self.reach.placed if self.reach is not None else others
        return Surroundings(
            position=np.asarray(pose.position, dtype=float), up=quat_to_matrix(pose.orientation)[:, 2],
            pixels=pixels.get(name, 0), others=others,
            obstacles={n: np.asarray(at, dtype=float) for n, at in placed.items() if n != name},
            arms={n: np.asarray(e.pose.position, dtype=float) for n, e in world.effectors.items()},
            busy=frozenset(n for n, e in world.effectors.items() if e.busy),
        )

    def _place_obstacles(self, world: WorldState | None) -> None:
        if self.reach is not None and world is not None:
            # an object in a hand, or one an arm has set out for, stands at its goal: a put-down planned now must
            # not meet it there later
            working = {e.working_on for e in world.effectors.values() if e.working_on is not None}
            self.reach.place_obstacles({n: (o.position, o.orientation) for n, o in world.objects.items()
                                        if n in self.scenario.objects}, carried_at_goal=True, working_on=working)

    def _stand(self, name: str, world: WorldState | None) -> bool:
        """For a mobile manipulator, put the reachability filter's arm at the object's station (``world.mobile``);
        False when no station reaches the object and its goal. A fixed arm stands where it is mounted."""
        if self.stations is None:
            return True
        pose = world.objects.get(name) if world is not None else None
        spec = self.scenario.objects[name]
        xy = (pose.position[0], pose.position[1]) if pose is not None else spec.start
        st = self.stations.find(world, xy, spec.goal)
        self.standing[name] = None if st is None else round(st.u, 2)
        if st is None:
            return False
        if self.reach is not None:
            self.reach.move_base(*self.stations.arm_base(st.u))
        self.base_of[name] = self.stations.base_triple(st.u)
        return True

    def _still(self, name: str, now: Surroundings | None, world: WorldState | None) -> ObjectGrasp | None:
        """The kept result of ``name`` if nothing it depends on changed since it was scored (``Rescoring``); its
        kept grasp re-checked against the planner if the layout of obstacles changed (far from its arm's way).
        A mobile manipulator's also needs the same station as it was scored from."""
        kept = self.kept.get(name)
        if now is None or kept is None or self.rescoring.due(name, now) is not None:
            return None
        if self.stations is not None and (not self._stand(name, world)
                                          or self.standing.get(name) != self.stood.get(name)):
            return None
        if self.reach is not None and self.layouts.get(name) != self.reach.layout and kept.score > 0:
            rechecked = self._kept_result(kept, name, world)
            if rechecked.score <= 0:
                return None
            self.layouts[name] = self.reach.layout
        self.skipped += 1
        return kept

    def frame_needed(self, world: WorldState) -> bool:
        """Whether a frame of ``world`` could change any published score, judged from the world state alone: an
        object came to or left a hand or its goal, one is due (``Rescoring``, its view taken as good as when it
        was scored), the planner's obstacles stand elsewhere, or a hand moved (it may have hidden or uncovered
        an object). When not, a frame is not worth rendering: every score would be kept."""
        held, placed = self._held(world), self._placed(world)
        if (held, placed) != self.statuses or self.world_scored is None:
            return True
        if any(float(np.linalg.norm(np.subtract(pose.position, self.world_scored.hands[h].position))) > MOVED / 6
               for h, pose in world.hands.items() if h in self.world_scored.hands):
            return True
        self._place_obstacles(world)
        for name in self.scenario.objects:
            if name in held or name in placed:
                continue
            kept, anchor = self.kept.get(name), self.rescoring.scored_in.get(name)
            if kept is None or anchor is None:
                return True
            if self.reach is not None and kept.score > 0 and self.layouts.get(name) != self.reach.layout:
                return True
            now = self._surroundings(name, world, {name: anchor.anchor.pixels})
            if now is None or self.rescoring.due(name, now) is not None:
                return True
        return False

    def _crops(self, frame: Frame) -> dict[str, Crop]:
        h = frame.header
        points, index = depth_to_points(frame.depth, h.view_matrix, h.proj_matrix, h.near, h.far)
        detections = detect_objects(points, index, frame.seg, h.labels)
        return self.crops.update(points, index, frame.seg, detections, h.base.position, h.base.orientation)

    def _cloud(self, name: str, crop: Crop, camera: CameraHeader | None) -> tuple[np.ndarray, View | None]:
        """What an object is scored on: a symmetric object's crop completed by a half turn (``complete``), any other
        object's crop as seen, with the camera's view of it (its hidden side unknown: ``grasping.sight``)."""
        if self.scenario.objects[name].symmetric:
            return (complete_by_half_turn(crop.points) if self.complete else crop.points), None
        if camera is None:
            return crop.points, None
        at = transform(np.asarray(camera.camera.position, dtype=float)[None], crop.base_from_world)[0]
        return crop.points, View.of(crop.points, at, pixel_pitch(camera.proj_matrix, camera.height))

    def _score_one(self, name: str, crop: Crop | None, held: bool, world: WorldState | None,
                   base: Pose, camera: CameraHeader | None = None) -> ObjectGrasp:
        """Today's full scoring of one object from its crop (or 0, or the better view's grasp); ``camera``: the
        frame's header, whose camera an object that is not symmetric is judged from."""
        if not within_payload(self.scenario.objects[name].mass, self.payload_kg):
            self._note(name, "payload")
            return ObjectGrasp(object=name, score=0.0, liftable=False)
        stands = self._stand(name, world)
        self.stood[name] = self.standing.get(name)
        if not stands:
            self._note(name, "no station")
            return ObjectGrasp(object=name, score=0.0)
        seen = len(crop.points) if crop is not None else 0
        centre = crop.to_world(crop.centre[None])[0] if crop is not None else None
        self.own.pop(name, None)
        if not held and self._hidden(name, seen, centre, world):
            self._note(name, "hidden", crop)
            return self._kept(name, world)
        if crop is None or centre is None or seen < MIN_CROP_POINTS or held:
            self._note(name, "held" if held else "unseen", None if held else crop)
            return ObjectGrasp(object=name, score=0.0)
        cloud, view = self._cloud(name, crop, camera)
        result = score_object(
            cloud, crop.obstacles, table_height(crop), self.gripper, self._delivery(name, centre, world),
            self.rng, base=base, params=self.params, keep=self.keep, hand=self.hand, view=view,
        )
        self._note(name, "scored", crop, result)
        latest = result.message(name, (float(centre[0]), float(centre[1]), float(centre[2])))
        self.own[name] = latest.score
        self.last[name] = self.smoothed(name, latest)
        return self.last[name]

    def score_frame(
        self, frame: Frame, world: WorldState | None = None, only: Sequence[str] | None = None
    ) -> GraspScores:
        """Score every object of the scenario (or those named in ``only``) in one camera frame; with a world state,
        an object nothing it depends on has moved for since it was scored keeps its result (``Rescoring``), and a
        frame in which no object needs scoring is not turned into a cloud at all."""
        h = frame.header
        t0 = time.perf_counter()
        held, placed = self._held(world), self._placed(world)
        self.statuses, self.world_scored = (held, placed), world
        if self.keep:
            self.passed = {}
        self._place_obstacles(world)
        names = list(self.scenario.objects if only is None else only)
        pixels = visible_pixels(frame.depth, frame.seg, h.labels, h.near, h.far) if world is not None else {}
        objects: dict[str, ObjectGrasp] = {}
        now: dict[str, Surroundings | None] = {}
        for name in names:
            if name in placed or name in held:
                self.rescoring.forget(name)
                self.kept.pop(name, None)
                if name in placed:
                    objects[name] = ObjectGrasp(object=name, score=0.0)
                    self._note(name, "placed")
                continue
            now[name] = self._surroundings(name, world, pixels) if world is not None else None
            still = self._still(name, now[name], world)
            if still is not None:
                objects[name] = still
        due = [n for n in names if n not in objects]
        crops = self._crops(frame) if any(n not in held for n in due) else {}
        for name in due:
            objects[name] = self._score_one(name, crops.get(name), name in held, world, h.base, h)
            seen = now.get(name)
            if seen is not None:
                self.rescoring.scored(name, seen, self.own.get(name, objects[name].score))
                self.kept[name] = objects[name]
                self.layouts[name] = self.reach.layout if self.reach is not None else ()
        self.seq += 1
        latency = (time.time() - h.wall_time) * 1e3 if h.wall_time > 0 else (time.perf_counter() - t0) * 1e3
        return GraspScores(
            robot=self.robot, seq=self.seq, frame_seq=h.seq, sim_time=h.sim_time, latency_ms=max(0.0, latency),
            objects={n: objects[n] for n in names},
        )


RESEND_WAITED_WALL_S = 0.25  # how often a module resends its last scores to a world that says it waits on them
RESEND_BUSY_WALL_S = 1.0  # how often a module whose robot is busy sends its last scores again, as a sign of life


class HeadCamera:
    """One robot's simulated head camera, rendered in its grasp module from the world's states: a frame is due
    ``period`` simulated seconds after the last (``1/hz``, at most ``world.pacing.max_frame_period``), and a due
    frame of a world in which nothing moved since the last rendered one is ``still`` (not rendered)."""

    def __init__(self, scenario: Scenario, robot: str, spec: CameraSpec, seed: int = 0) -> None:
        self.robot = robot
        self.spec = spec
        self.period = min(1.0 / spec.hz, max_frame_period())
        index = [t.name for t in scenario.teammates].index(robot)
        self.noise: SensorNoise | None = depth_noise(spec, seed + index)
        self.mirror = SceneMirror(scenario)
        self.shown: WorldState | None = None  # the state behind the last rendered frame
        self.last = -math.inf  # simulated time of the last frame, rendered or still
        self.seq = 0

    def due(self, state: WorldState) -> bool:
        return state.sim_time >= self.last + self.period

    def still(self, state: WorldState) -> bool:
        """Whether nothing has moved in ``state`` since the last rendered frame; a due frame is taken either way."""
        self.last, self.seq = state.sim_time, self.seq + 1
        return self.shown is not None and view_change(self.shown, state) < STILL

    def render(self, state: WorldState) -> Frame:
        self.shown = state
        return Frame(*self.mirror.render(self.robot, self.seq, state, self.spec, self.noise))

    def close(self) -> None:
        self.mirror.close()


class GraspModule:
    """The process's bus side: keeps the latest world state (and bus frame), scores one frame at a time, publishes."""

    def __init__(
        self, bus: Bus, scorer: GraspScorer, worker: ThreadPoolExecutor, camera: HeadCamera | None = None,
        recording: Recording | None = None,
    ) -> None:
        self.bus = bus
        self.scorer = scorer
        self.worker = worker
        self.camera = camera  # None: frames come on the bus
        # the run's recording of frames and passes (``grasping.grasp_log``); none at all when it is off
        self.grasp_log = (GraspLog(recording, scorer.robot, scorer.gripper, scorer.hand)
                          if recording and recording.on else None)
        if self.grasp_log is not None:
            scorer.keep = TOP_CANDIDATES
        self.world: WorldState | None = None
        self.latest: Frame | None = None
        self.pending = asyncio.Event()
        self.dropped = 0
        self.published = 0
        self.still = 0  # frames of a still world, answered with the last scores
        self.planned = 0
        self.kept = 0  # the scorer's ``skipped`` when last logged
        self.scores: GraspScores | None = None  # the last published
        self.sent_wall = -math.inf  # wall time they were published
        self.resent = 0  # times they went again to a world that waited on them

    def connect(self) -> None:
        robot = self.scorer.robot
        self.bus.subscribe(self.bus.keys.world_state(), WorldState, self.on_world)
        if self.camera is None:
            self.bus.subscribe_raw(self.bus.keys.camera(robot), decode_frame, self.on_frame)

    def on_world(self, msg: WorldState, _key: str) -> None:
        if self.world is None or msg.seq > self.world.seq or msg.sim_time < self.world.sim_time:
            self.world = msg
            if self.camera is not None and (self.camera.due(msg) or self._waited_on(msg)):
                self.pending.set()

    def _busy(self, state: WorldState) -> bool:
        """Whether this module's robot executes a command in ``state`` and has not begun to retreat: it decides
        nothing until the command ends, the world does not wait on its scores meanwhile (``world.pacing``), so no
        frame is rendered for them; the last ones go again every ``RESEND_BUSY_WALL_S``, unchanged, to show the
        module alive. From the retreat on, frames are taken as usual, so the robot has fresh scores when it ends."""
        effector = state.effectors.get(self.scorer.robot)
        return effector is not None and effector.busy and not effector.retreating

    def _waited_on(self, state: WorldState) -> bool:
        """Whether ``state`` says the world waits on this robot's scores while this module has nothing due: its
        last scores were lost on the way, and without them again the world would wait until it counted the module
        as hung (``world.pacing``); asked at most every ``RESEND_WAITED_WALL_S``."""
        return (self.scores is not None and self.scorer.robot in state.paced_by
                and time.monotonic() - self.sent_wall >= RESEND_WAITED_WALL_S)

    def on_frame(self, frame: tuple[CameraHeader, np.ndarray, np.ndarray], _key: str) -> None:
        header, depth, seg = frame
        if header.robot != self.scorer.robot:
            return
        if self.latest is not None:
            self.dropped += 1
        self.latest = Frame(header, depth, seg)
        self.pending.set()

    def _rendered(self, state: WorldState) -> GraspScores:
        """Render the camera in ``state`` and score the frame (in the worker thread: both hold the GIL in C)."""
        assert self.camera is not None
        return self._score(self.camera.render(state), state)

    def _score(self, frame: Frame, world: WorldState | None) -> GraspScores:
        """Score ``frame`` (in the worker thread); with a recording, log the frame and the pass next in the worker,
        after the scores are handed back to be published (logging delays neither them nor the bus)."""
        scores = self.scorer.score_frame(frame, world)
        if self.grasp_log is not None:
            try:
                self.worker.submit(self._log, frame, self.scorer.passed, scores)
            except RuntimeError:  # the worker is shutting down
                pass
        return scores

    def _log(self, frame: Frame, passed: Mapping[str, Scored], scores: GraspScores) -> None:
        assert self.grasp_log is not None
        try:
            self.grasp_log.images(frame.header, frame.depth, frame.seg)
            self.grasp_log.scored(passed, scores)
        except Exception:  # noqa: BLE001 - the recording's loss only, never this robot's scores
            log.exception("frame %d not recorded", frame.header.seq)

    def _republished(self, state: WorldState) -> GraspScores | None:
        """The last scores again, for a still world at ``state``'s simulated time; None before any."""
        if self.scores is None or self.camera is None:
            return None
        self.scorer.seq += 1
        self.still += 1
        return self.scores.model_copy(update={
            "seq": self.scorer.seq, "frame_seq": self.camera.seq, "sim_time": state.sim_time, "latency_ms": 0.0})

    async def _scored(self, work: Callable[..., GraspScores], *args: object) -> GraspScores | None:
        """``work(*args)`` in the worker thread (rendering and scoring hold the GIL in C, not the bus); None when
        it failed."""
        try:
            return await asyncio.get_running_loop().run_in_executor(self.worker, work, *args)
        except Exception:  # noqa: BLE001 - one frame that cannot be scored must not end this robot's scores
            self.dropped += 1
            log.exception("a frame could not be rendered or scored; dropped")
            return None

    async def _next(self) -> tuple[GraspScores, bool]:
        """The next scores to publish, and whether they are new (not the last ones again for a still world)."""
        while True:
            await self.pending.wait()
            self.pending.clear()
            scores: GraspScores | None = None
            if self.camera is None:
                frame, self.latest = self.latest, None
                if frame is not None:
                    scores = await self._scored(self._score, frame, self.world)
            elif (state := self.world) is not None and self._busy(state):
                if self.scores is not None and time.monotonic() - self.sent_wall >= RESEND_BUSY_WALL_S:
                    return self.scores, False
            elif state is not None and self.camera.due(state):
                if (self.camera.still(state) or not self.scorer.frame_needed(state)) and (
                        again := self._republished(state)) is not None:
                    return again, False
                scores = await self._scored(self._rendered, state)
            elif state is not None and self._waited_on(state):
                assert self.scores is not None
                self.resent += 1
                return self.scores, False
            if scores is not None:
                return scores, True

    async def serve(self) -> None:
        while True:
            scores, new = await self._next()
            self.bus.publish(self.bus.keys.grasp_scores(self.scorer.robot), scores)
            self.published += 1
            self.sent_wall = time.monotonic()
            self.scores = scores
            if not new:
                if self.grasp_log is not None:  # a still world's scores again: only the series, kept continuous
                    self.grasp_log.series(scores)
                continue
            planned = self.scorer.reach.plans_made if self.scorer.reach is not None else 0
            log.info(
                "frame %d: %s (%.0f ms, %d plans, %d kept)", scores.frame_seq,
                ", ".join(f"{n} {g.score:.0f}" for n, g in scores.objects.items()), scores.latency_ms,
                planned - self.planned, self.scorer.skipped - self.kept,
            )
            self.planned = planned
            self.kept = self.scorer.skipped


async def run(
    scenario: Scenario, robot: str, bus_config: BusConfig, team: str, seed: int = 0, camera: str = "sim",
    camera_hz: float | None = None, recording: Recording | None = None,
) -> int:
    """Serve ``robot``'s grasp scores to ``team`` until cancelled (0) or the world server goes (EXIT_WORLD_GONE);
    the bus session is always closed. ``camera``: "sim" renders the head camera here (at ``camera_hz`` frames per
    simulated second, default the scenario's; 0: none), "bus" takes frames from ``keys.camera``."""

    spec = scenario.robot(robot).camera
    spec = spec if camera_hz is None else spec.model_copy(update={"hz": camera_hz})
    # a module with no camera publishes nothing: it must not announce itself for the world to wait on (world.pacing)
    blind = camera == "sim" and spec.hz <= 0

    async def start(shell: Shell) -> int:
        shell.on_close(lambda: log.info("grasp module for %s stopped", robot))
        if blind:
            log.warning("grasp module for %s: camera at 0 frames a second, no scores will be published", robot)
        ik = IKSolver(scenario, robots=[robot])
        shell.on_close(ik.close)
        worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"grasp-{robot}")
        shell.on_close(lambda: worker.shutdown(wait=True, cancel_futures=True))
        head = None
        if camera == "sim" and not blind:
            head = HeadCamera(scenario, robot, spec, seed)
            shell.on_close(head.close)
            log.info("camera %s: %dx%d, a frame at most every %.2f simulated s", robot, spec.width, spec.height,
                     head.period)
        module = GraspModule(shell.bus, GraspScorer(scenario, robot, Reachability(ik, robot), seed=seed), worker,
                             head, shell.recording)
        module.connect()
        if not blind:  # announced once it takes frames: a frame sent to a module still loading would be lost
            shell.bus.declare_alive(shell.name)
        log.info("grasp module for %s up (%s gripper)", robot, scenario.robot(robot).gripper.orientation)
        return await _serving(module)

    return await Shell(bus_config, team, f"grasp-{robot}", watch_world=True, recording=recording).run(start)


async def _serving(module: GraspModule) -> int:
    await module.serve()
    return 0
