"""A robot teammate: its own copy of the task tree driven by an update loop, performing behaviors in the world.

Each cycle it recomputes every behavior's activation potential from the latest world state, lets the tree
pick the best eligible behavior, claims it from its peers (``PeerProtocol``) and, when it wins, performs the
pick-and-place through the world server. A node is done only when the world reports the object at its goal.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import itertools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agents.feasibility import ObjectPose, Stillness, TableView, Verdict, ZeroClock, judge
from agents.metric import activation_potential, distance_metric, inverse_distance
from agents.peer import PeerProtocol, PeerTiming
from agents.tree import TaskTree
from agents.tree_log import TreeLog
from agents.watch import PersonWatch
from bus.config import BusConfig
from bus.faults import FaultPlan
from bus.lifecycle import Shell
from bus.messages import (
    ArmStop,
    DialogAnswer,
    GraspScores,
    IntentEvent,
    NodeEvent,
    PickPlace,
    PickPlaceResult,
    Pose,
    Question,
    WorldState,
)
from bus.recording import Recording, claims_log, commands_log, dialog_log, intent_estimate
from bus.session import Bus
from grasping.nominal import box_orientation, nominal_grasp, snap_to_gripper
from scenarios.goals import at_goal, rest_height
from scenarios.schema import MOBILE_MODELS, Scenario
from world.pacing import HUNG_WALL_S, SCORE_STALE_SIM_S

if TYPE_CHECKING:
    from world.mobile import Stations

log = logging.getLogger("hrteam.robot")


@dataclass(frozen=True)
class RobotTiming:
    """Wall-clock periods of the robot's own loop (seconds)."""

    cycle: float = 0.05
    command_timeout: float = 600.0
    command_resend: float = 2.0
    busy_retry: float = 0.2
    failed_lower_cycles: int = 100
    max_attempts: int = 2
    grasp_wait: float = 30.0
    stall: float = 60.0
    linger: float = 1.0


# The detected centre of a one-view crop is off by a centimetre or two (it leans towards the camera); the
# grasp is moved with the object only when the object itself has moved since the frame, by more than that.
MOVED_SINCE_FRAME = 0.03
# The grasp score (0-100) of an object already at its goal: ``perform`` finds it there and reports it placed.
FULL_SCORE = 100.0
# A published grasp farther than this (m) from its object's current position is no grasp of it.
GRASP_NEAR = 0.3


def _xyz(v: tuple[float, ...] | list[float]) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


class TaskImpossible(Exception):
    """The task can no longer be completed (see ``agents.feasibility``), or nobody made progress for too long."""


class RobotTeammate:
    """One robot: update loop, claims through its peer protocol, pick-and-place through the world server."""

    def __init__(
        self,
        scenario: Scenario,
        name: str,
        bus: Bus,
        timing: RobotTiming = RobotTiming(),
        peer_timing: PeerTiming = PeerTiming(),
        seed: int = 0,
        recording: Recording | None = None,
    ) -> None:
        self.scenario = scenario
        self.me = name
        self.spec = scenario.robot(name)
        self.stations: Stations | None = None
        if self.spec.model in MOBILE_MODELS:  # the simulator's geometry only for a mobile base
            from world.mobile import Stations

            self.stations = Stations(scenario, name)
        self.bus = bus
        self.keys = bus.keys
        self.timing = timing
        self.tree = TaskTree.from_spec(scenario.task)
        self.world: WorldState | None = None
        self.world_seen = asyncio.Event()
        self.grasps: GraspScores | None = None
        self.grasps_seen = asyncio.Event()
        self.attempts: dict[str, int] = {}
        teammates = {t.name for t in scenario.teammates}
        self.peers = PeerProtocol(name, self.tree, teammates, bus, peer_timing, sim_time=self._sim_time,
                                  people=frozenset(h.name for h in scenario.humans))
        self._results: dict[str, asyncio.Future[PickPlaceResult]] = {}
        self._request_ids = itertools.count(1)
        self.robots = teammates
        self.watch = PersonWatch(scenario, seed=seed + sum(map(ord, name))) if scenario.humans else None
        self.conflict = asyncio.Event()
        self._conflict_with: tuple[str, str] | None = None
        self._conceded: dict[str, str] = {}
        self._answers: dict[str, asyncio.Future[DialogAnswer]] = {}
        self._question_ids = itertools.count(1)
        self.dialogs = 0
        self.running = False
        self.state_gaps: collections.deque[float] = collections.deque(maxlen=20_000)
        self.zeros = ZeroClock(scenario.metric.min_grasp_score)
        self.still = Stillness()
        self._impossible_since: float | None = None
        self.recording = recording if recording is not None else Recording.off(name)
        self.tree_log = TreeLog(self.recording, name, self.tree)
        self.peers.claim_log = lambda line: self.recording.text(claims_log(name), line, sim_s=self._sim_time())

    @property
    def grasp_mode(self) -> bool:
        """Whether this robot decides on grasp scores (the distance-and-grasp metric)."""
        return self.scenario.metric.mode == "distance-and-grasp"

    def connect(self) -> None:
        self.bus.subscribe(self.keys.world_state(), WorldState, self._on_world)
        self.bus.subscribe(self.keys.world_reply(self.me), PickPlaceResult, self._on_result)
        if self.grasp_mode:  # whether every live robot scores an object 0
            self.bus.subscribe(self.keys.grasp_scores_all(), GraspScores, self._on_team_grasps)
        else:
            self.bus.subscribe(self.keys.grasp_scores(self.me), GraspScores, self._on_grasps)
        self.bus.subscribe(self.keys.answer(self.me), DialogAnswer, self._on_answer)
        self.peers.connect()

    def _on_answer(self, msg: DialogAnswer, _key: str) -> None:
        fut = self._answers.get(msg.id)
        if msg.robot == self.me and fut is not None and not fut.done():
            fut.set_result(msg)

    def _on_team_grasps(self, msg: GraspScores, key: str) -> None:
        """Any robot's scores (its own module's key only), for judging what no live robot can grasp; this robot's
        own are also the scores it decides on."""
        if (msg.robot in self.robots or msg.robot == self.me) and key == self.keys.grasp_scores(msg.robot):
            scores = {name: g.score for name, g in msg.objects.items()}
            self.zeros.observe(msg.robot, msg.sim_time, scores, self.scenario.objects)
            self._on_grasps(msg, key)

    def _on_grasps(self, msg: GraspScores, _key: str) -> None:
        if msg.robot == self.me and (self.grasps is None or msg.seq > self.grasps.seq or msg.seq == 0):
            self.grasps = msg
            self.grasps_seen.set()

    def _on_world(self, msg: WorldState, _key: str) -> None:
        if self.world is None or msg.seq > self.world.seq:
            if self.world is not None:
                self.state_gaps.append(msg.sim_time - self.world.sim_time)
            self.world = msg
            self.world_seen.set()
            moving = {**{n: p.position for n, p in msg.objects.items()},
                      **{n: e.pose.position for n, e in msg.effectors.items()}}
            self.still.observe(msg.sim_time, moving, any(e.busy for e in msg.effectors.values()))
            if self.watch is not None:
                self._watch_people(msg)

    def _watch_people(self, world: WorldState) -> None:
        """Theory of mind: fold the observed hands into each person's model and mirror it into this tree."""
        assert self.watch is not None
        robot_working = {n for n, b in self.tree.behaviors.items() if b.working_by in self.robots}
        for obs in self.watch.observe(world, robot_working):
            model = self.watch.models[obs.human]
            if obs.intent is not None and obs.node is not None:
                self.recording.text(intent_estimate(self.me, obs.human), f"{obs.human} reaches for {obs.intent} "
                                    f"({obs.node}, confidence {obs.confidence:.2f})", sim_s=world.sim_time)
                self.bus.publish(self.keys.intent(self.me), IntentEvent(
                    robot=self.me, human=obs.human, object=obs.intent, node=obs.node, confidence=obs.confidence,
                    wall_time=time.time(), sim_time=world.sim_time,
                ))
            for node in obs.placed:
                self.tree.set_done(node, obs.human)
        for human, model in self.watch.models.items():
            for node, state in model.changes().items():
                self.bus.publish(self.keys.event(self.me), NodeEvent(
                    agent=f"{self.me}/model:{human}", node=node, state=state, wall_time=time.time(),
                    sim_time=world.sim_time,
                ))
            on = model.working_on()
            for name, b in self.tree.behaviors.items():
                if b.working_by == human and name != on:
                    self.tree.clear_working(name, human)
            if on is None or self.tree.behaviors[on].done or self._conceded.get(human) == on:
                continue
            b = self.tree.behaviors[on]
            if b.working_by is None and self.tree.is_eligible(on):
                self.tree.set_working(on, human)
            elif b.working_by == self.me and self._conflict_with is None:
                self._conflict_with = (human, on)
                self.conflict.set()
        if self.running:
            self.peers.emit_changes()

    def _on_result(self, msg: PickPlaceResult, _key: str) -> None:
        fut = self._results.get(msg.request_id)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    def _sim_time(self) -> float:
        return self.world.sim_time if self.world is not None else 0.0

    def grasp_score(self, obj: str) -> float:
        """This robot's latest filtered grasp score (0-100) for ``obj``; 0 until its grasp module has seen it."""
        g = self.grasps.objects.get(obj) if self.grasps is not None else None
        return g.score if g is not None else 0.0

    def potentials(self) -> dict[str, float]:
        """Every behavior's activation potential for this robot, from the latest world state and grasp scores."""
        world = self.world
        if world is None or self.me not in world.effectors:
            return {}
        effector = world.effectors[self.me].pose.position
        out: dict[str, float] = {}
        for name, b in self.tree.behaviors.items():
            pose = world.objects.get(b.object)
            if pose is not None:
                distance = self._distance(b.object, effector, pose.position)
                score = self.grasp_score(b.object)
                if not b.done and at_goal(self.scenario, b.object, pose.position, pose.orientation):
                    # not scored there, but nothing to grasp: e.g. a teammate placed it and died before saying so
                    score = FULL_SCORE
                out[name] = activation_potential(distance, score, self.scenario.metric)
        return out

    def _distance(self, obj: str, effector: Sequence[float], at: Sequence[float]) -> float:
        """The distance term: inverse distance from the end effector to the object for a fixed arm; for a mobile
        manipulator, from the drive to its station for the object plus the arm's reach from there (0 when no
        station reaches the object and its goal)."""
        if self.stations is None:
            return distance_metric(effector, at)
        st = self.stations.find(self.world, at[:2], self.scenario.objects[obj].goal)
        return 0.0 if st is None else inverse_distance(st.travel + st.reach)

    def _base_for(self, obj: str, at: Sequence[float]) -> tuple[float, float, float]:
        """The arm base a grasp is snapped for: where it is mounted, or the mobile base's station for ``obj``."""
        if self.stations is not None:
            st = self.stations.find(self.world, at[:2], self.scenario.objects[obj].goal)
            if st is not None:
                return self.stations.base_triple(st.u)
        return self.spec.base

    def grasp_for(self, obj: str) -> Pose:
        """The grasp to execute: the grasp module's best filtered grasp, moved with the object since its frame;
        the gripper's nominal grasp when the module found none (a robot still tries what it was told to)."""
        assert self.world is not None
        pose = self.world.objects[obj]
        g = self.grasps.objects.get(obj) if self.grasps is not None else None
        if g is not None and g.score > 0 and g.grasp is not None:
            position = g.grasp.position
            if g.position is not None:
                shift = [now - then for now, then in zip(pose.position, g.position, strict=True)]
                if math.hypot(*shift) > MOVED_SINCE_FRAME:
                    x, y, z = (q + d for q, d in zip(position, shift, strict=True))
                    position = (x, y, z)
            finite = all(map(math.isfinite, position))
            if finite and math.dist(position, pose.position) <= GRASP_NEAR:
                grasp = Pose(position=position, orientation=g.grasp.orientation)
                return snap_to_gripper(
                    grasp, self.spec.gripper, self._base_for(obj, pose.position), self.scenario.world.table_top,
                    box_orientation(self.scenario.objects[obj], pose.orientation),
                )
            log.warning("%s: published grasp for %s is %s; using the nominal grasp", self.me, obj,
                        "nowhere near it" if finite else "not finite")
        spec = self.scenario.objects[obj]
        return nominal_grasp(pose.position, pose.orientation, spec, self.spec.gripper,
                             self._base_for(obj, pose.position))

    def feasibility(self) -> Verdict:
        """Whether the team can still complete the task, from this robot's tree and the latest world and scores."""
        assert self.world is not None
        robots = frozenset({self.me} | self.peers.core.alive)
        if any(b.working_by is not None for b in self.tree.behaviors.values()):
            self.still.observe(self.world.sim_time, {}, busy=True)
        view = TableView(
            objects={n: ObjectPose(p.position, p.orientation) for n, p in self.world.objects.items()},
            robots=robots,
            zeroed_for=self.zeros.zeroed_for(robots, self.still.since),
            gave_up={self.me: frozenset(n for n, k in self.attempts.items() if k >= self.timing.max_attempts)},
            people=bool(self.peers.core.people_alive),
            grasp_mode=self.grasp_mode,
        )
        return judge(self.tree, self.scenario, view)

    def check_possible(self) -> None:
        """Raise TaskImpossible once the task has been impossible (``feasibility``) for ``IMPOSSIBLE_HOLD_SIM_S``."""
        if self.world is None:
            return
        verdict = self.feasibility()
        now = self.world.sim_time
        if verdict.possible:
            self._impossible_since = None
            return
        if self._impossible_since is None:
            self._impossible_since = now
        if now - self._impossible_since >= IMPOSSIBLE_HOLD_SIM_S:
            raise TaskImpossible(f"at {now:.1f} s simulated: {verdict.message()}")

    async def watch_feasibility(self) -> None:
        """Check every cycle, also while this robot's own arm works: raises TaskImpossible (never returns); the tree
        goes into the recording from here too, so it shows what happens while the arm works."""
        while True:
            self.check_possible()
            self.tree_log.update(self.potentials, self._sim_time())
            await asyncio.sleep(self.timing.cycle)

    async def perform(self, node: str) -> PickPlaceResult:
        """Pick and place the behavior's object through the world server; the world's account of what happened."""
        b = self.tree.behaviors[node]
        obj = self.scenario.objects[b.object]
        pose = self.world.objects.get(b.object) if self.world is not None else None
        if pose is not None and at_goal(self.scenario, b.object, pose.position, pose.orientation):
            # e.g. a teammate placed it and died before saying so: the world shows it done, nothing to move
            log.info("%s: %s -> placed (already at its goal)", self.me, node)
            return PickPlaceResult(request_id=f"{self.me}-seen", robot=self.me, object=b.object, outcome="placed",
                                   detail="already at its goal", object_pose=pose)
        grasp = self.grasp_for(b.object)
        goal = (obj.goal[0], obj.goal[1], rest_height(self.scenario, b.object))
        while True:
            rid = f"{self.me}-{next(self._request_ids)}"
            fut: asyncio.Future[PickPlaceResult] = asyncio.get_running_loop().create_future()
            self._results[rid] = fut
            cmd = PickPlace(request_id=rid, robot=self.me, object=b.object, grasp=grasp, goal=goal)
            self.recording.text(commands_log(self.me), f"{rid} {node}: pick {b.object} at "
                                f"{_xyz(grasp.position)}, place at {_xyz(goal)}", sim_s=self._sim_time())
            self.bus.publish(self.keys.world_command(self.me), cmd)
            try:
                result, decision = await self._await_result(node, cmd, fut)
            finally:
                self._results.pop(rid, None)
            if decision == "concede":
                await self._hands_clear(b.object)
                grasp = self.grasp_for(b.object)
                continue
            if result.outcome != "busy":
                break
            await asyncio.sleep(self.timing.busy_retry)
        log.info("%s: %s -> %s %s", self.me, node, result.outcome, result.detail)
        self.recording.text(commands_log(self.me), f"{result.request_id} {node}: {result.outcome} {result.detail}",
                            level="INFO" if result.outcome == "placed" else "WARN", sim_s=self._sim_time())
        return result

    async def _hands_clear(self, obj: str) -> None:
        """Before resuming on an object a person has just left to us: wait until every hand is ``HAND_CLEAR``
        from it and it stands still, at most ``CLEAR_WAIT_SIM_S`` simulated seconds (their hand is still
        withdrawing)."""
        start = self._sim_time()
        last = None
        while self._sim_time() - start < CLEAR_WAIT_SIM_S and self.world is not None:
            here = self.world.objects[obj].position
            hands = [h.position for h in self.world.hands.values()]
            still = last is not None and math.dist(last, here) < 0.002
            if still and all(math.dist(h, here) > HAND_CLEAR for h in hands):
                return
            last = here
            await asyncio.sleep(self.timing.cycle)

    async def _await_result(
        self, node: str, command: PickPlace, fut: asyncio.Future[PickPlaceResult]
    ) -> tuple[PickPlaceResult, str | None]:
        """Wait for the world's result; if a person turns out to want the same node meanwhile (case c), stop the
        arm and ask them once: (result, "continue" | "concede" | None when nobody interfered)."""
        self.conflict.clear()
        self._conflict_with = None
        conflict = asyncio.ensure_future(self.conflict.wait())
        deadline = time.monotonic() + self.timing.command_timeout
        try:
            while True:
                waits: set[asyncio.Future[Any]] = {fut, conflict}
                done, _ = await asyncio.wait(waits, timeout=self.timing.command_resend,
                                             return_when=asyncio.FIRST_COMPLETED)
                if done or time.monotonic() > deadline:
                    break
                self.bus.publish(self.keys.world_command(self.me), command)  # lost command or reply: the world dedups
        finally:
            conflict.cancel()
        if fut in done:
            return fut.result(), None
        if self._conflict_with is None:
            raise TimeoutError(f"no result for {command.request_id}")
        human, _ = self._conflict_with
        self.bus.publish(self.keys.world_stop(self.me), ArmStop(robot=self.me, request_id=command.request_id))
        decision = await self.ask(human, node)
        result = await asyncio.wait_for(fut, self.timing.command_timeout)
        self._conflict_with = None
        if decision == "concede":
            self._conceded[human] = node
            self.tree.clear_working(node, human)
            if self.watch is not None:
                self.watch.models[human].on_idle()
            return result, "concede"
        return result, "continue"

    async def ask(self, human: str, node: str) -> str:
        """One yes/no question to the person; no answer within the scenario's timeout means they continue."""
        qid = f"{self.me}-q{next(self._question_ids)}"
        fut: asyncio.Future[DialogAnswer] = asyncio.get_running_loop().create_future()
        self._answers[qid] = fut
        self.dialogs += 1
        obj = self.tree.behaviors[node].object
        self.bus.publish(self.keys.question(human), Question(
            id=qid, robot=self.me, human=human, node=node, object=obj, wall_time=time.time(),
        ))
        self.recording.text(dialog_log(human), f"{self.me} asks {human} ({qid}): do you want {node}?",
                            sim_s=self._sim_time())
        asked = self._sim_time()
        try:
            while not fut.done() and self._sim_time() - asked < self.scenario.intent.dialog_timeout_s:
                await asyncio.wait({fut}, timeout=self.timing.cycle)
        finally:
            self._answers.pop(qid, None)
        answered = fut.done()
        decision = fut.result().decision if answered else "continue"
        if not answered:  # no answer in time: the person continues, and the record says it was the timeout
            self.bus.publish(self.keys.answer(self.me), DialogAnswer(
                id=qid, human=human, robot=self.me, node=node, decision="continue", wall_time=time.time(),
                timed_out=True,
            ))
        log.info("%s asked %s about %s: %s", self.me, human, node, decision)
        self.recording.text(dialog_log(human), f"{self.me} ({qid}): {human} "
                            f"{'did not answer in time: continues' if not answered else decision + 's'}",
                            sim_s=self._sim_time())
        return decision

    def person_has(self, node: str) -> str | None:
        """Case (b): the person whose model already works on ``node`` (or an OR alternative of it), if any."""
        if self.watch is None:
            return None
        hit = self.watch.person_on(node)
        if hit is None or self._conceded.get(hit[0]) == node:
            return None
        return hit[0]

    async def _await_inputs(self) -> None:
        await self.world_seen.wait()
        try:
            await asyncio.wait_for(self.grasps_seen.wait(), self.timing.grasp_wait)
        except TimeoutError:
            log.warning("%s: no grasp scores after %.0fs; using nominal grasps", self.me, self.timing.grasp_wait)

    def scores_age(self) -> float | None:
        """How much older (simulated s) the grasp scores this robot decides on are than its world state; None when
        it does not decide on grasp scores."""
        if not self.grasp_mode or self.grasps is None or self.world is None:
            return None
        return self.world.sim_time - self.grasps.sim_time

    async def _fresh_scores(self) -> None:
        """After a command, wait for grasp scores of a frame at most ``SCORE_STALE_SIM_S`` older than now: the module
        renders nothing while its arm works (``world.pacing``), and the world waits on it from the command's end.
        Bounded by ``HUNG_WALL_S``, as long as the world would wait for a module that has gone silent."""
        if not self.grasp_mode or self.grasps is None:
            return
        due = self._sim_time() - SCORE_STALE_SIM_S
        deadline = time.monotonic() + HUNG_WALL_S
        while self.grasps.sim_time < due and (left := deadline - time.monotonic()) > 0:
            self.grasps_seen.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.grasps_seen.wait(), left)
        if self.grasps.sim_time < due:
            log.warning("%s: no grasp scores newer than %.1f s simulated; deciding on older ones", self.me, due)

    async def run(self) -> None:
        """Run the update loop until the whole task is done in this robot's tree."""
        await self._await_inputs()
        await self.peers.join()
        self.running = True
        progress = time.monotonic()
        while not self.tree.complete:
            self.check_possible()
            choice = self.tree.update(self.potentials())
            self.peers.emit_changes()
            if choice is not None and (human := self.person_has(choice)) is not None:
                self.tree.lower_activation(choice, self.peers.timing.lower_cycles)
                self.tree.behaviors[choice].active = False
                self.peers.emit_changes({choice: f"conceded to {human} (already active)"})
                continue
            if choice is not None and await self.peers.claim(choice):
                if (age := self.scores_age()) is not None:
                    log.info("%s: %s claimed on grasp scores %.2f s old (simulated)", self.me, choice, age)
                result = await self.perform(choice)
                await self._fresh_scores()
                placed = result.outcome == "placed"
                if result.outcome == "stopped":
                    self.peers.finish(
                        choice, False, self.peers.timing.lower_cycles * 5, "stopped: the person continues",
                    )
                    progress = time.monotonic()
                    continue
                self.attempts[choice] = self.attempts.get(choice, 0) + 1
                give_up = not placed and self.attempts[choice] >= self.timing.max_attempts
                lower = 10**9 if give_up else self.timing.failed_lower_cycles
                self.peers.finish(choice, placed, lower, f"{result.outcome} {result.detail}".strip())
                progress = time.monotonic()
                continue
            if any(b.working_by for b in self.tree.behaviors.values()):
                progress = time.monotonic()
            elif time.monotonic() - progress > self.timing.stall:
                raise TaskImpossible(f"no progress for {self.timing.stall:.0f}s: nothing this team can still do")
            self.peers.wake.clear()
            try:
                await asyncio.wait_for(self.peers.wake.wait(), self.timing.cycle)
            except TimeoutError:
                pass
        await self.peers.leave(self.timing.linger)


EXIT_IMPOSSIBLE = 3
# An impossible verdict must hold this long (simulated s) before the robot gives up: a pushed object may right itself.
IMPOSSIBLE_HOLD_SIM_S = 1.0
# A person's hand this far (m) from an object they conceded counts as withdrawn; never waited for longer than that.
HAND_CLEAR = 0.2
CLEAR_WAIT_SIM_S = 4.0
# World states further apart than this (simulated seconds) starve hand tracking; worth a warning at exit.
STARVED_GAP_SIM_S = 0.1


async def _work(robot: RobotTeammate) -> int:
    """The robot's part of the task to its exit code: 0 done, EXIT_IMPOSSIBLE when the team cannot finish it."""
    try:
        await _run_watched(robot)
    except TaskImpossible as exc:
        log.error("%s: giving up: %s", robot.me, exc)
        print(f"{robot.me}: task cannot complete: {exc}", flush=True)
        await robot.peers.leave(robot.timing.linger)
        return EXIT_IMPOSSIBLE
    log.info("%s: task complete (%d claims lost)", robot.me, robot.peers.claims_lost)
    return 0


async def _run_watched(robot: RobotTeammate) -> None:
    """The update loop raced against the feasibility watch (started once the team has joined)."""
    work = asyncio.create_task(robot.run())
    while not robot.running and not work.done():
        await asyncio.sleep(robot.timing.cycle)
    watch = asyncio.create_task(robot.watch_feasibility())
    try:
        await asyncio.wait({work, watch}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (work, watch):
            task.cancel()
    failed = watch.exception() if watch.done() and not watch.cancelled() else None
    if failed is not None:
        raise failed
    await work


async def run(
    scenario: Scenario, name: str, bus_config: BusConfig, team: str, faults: FaultPlan | None = None, seed: int = 0,
    recording: Recording | None = None,
) -> int:
    """Process entry: one robot in the process shell (its bus session closed on every exit path)."""

    async def start(shell: Shell) -> int:
        robot = RobotTeammate(scenario, name, shell.bus, seed=seed, recording=shell.recording)
        shell.on_close(lambda: _report_gaps(robot))
        robot.connect()
        return await _work(robot)

    return await Shell(bus_config, team, name, watch_world=True, faults=faults, recording=recording).run(start)


def _report_gaps(robot: RobotTeammate) -> None:
    """How steadily world states came, at exit: a warning when their gaps starved hand tracking."""
    if not robot.state_gaps:
        return
    gaps = sorted(robot.state_gaps)
    starved = gaps[int(0.95 * (len(gaps) - 1))] > STARVED_GAP_SIM_S
    (log.warning if starved else log.info)("%s: %d world states, simulated gap median %.3fs p95 %.3fs max %.3fs",
                                           robot.me, len(gaps) + 1, gaps[len(gaps) // 2],
                                           gaps[int(0.95 * (len(gaps) - 1))], gaps[-1])
