"""The world server process: one pybullet simulation stepped against wall-clock time, exposed over the bus.

It publishes ``WorldState`` (with every arm's joints, from which each grasp module renders its robot's head
camera: ``world.mirror``) at a steady rate, paces simulated time to the grasp modules' scores
(``world.pacing``), and executes ``PickPlace`` commands as real arm motion (``world.motion``), several arms at
once, replying with what the physics saw.
Each person of the scenario has a hand (``world.hand``) driven by ``HandCommand``s; an ``ArmStop`` halts a
robot's pick-and-place where it is (fingers open, weld released, a short retreat up) and answers it "stopped".
With ``world.park_s`` an arm that has finished waits above where it let go for its robot's next command, which
then sets out via home, or goes home when the wait is over (``Parked``).
When the run is recorded, the world logs its scene into the recording (``world.scene_log``) and each command's
outcome as a line at ``logs/world``.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import os
import time
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
import pybullet as p

from bus.config import BusConfig
from bus.lifecycle import WORLD, Shell
from bus.messages import (
    ArmStop,
    EffectorState,
    GraspScores,
    HandCommand,
    HandResult,
    PickPlace,
    PickPlaceResult,
    Pose,
    WorldState,
)
from bus.recording import Recording, world_log
from bus.security import grasp_member
from bus.session import Bus
from scenarios.schema import Scenario
from world.clearance import holding
from world.hand import HandController, build_hands
from world.motion import Arm, ArmMotion, IKSolver, MotionResult
from world.pacing import ScorePacer
from world.scene import TIMESTEP, Scene, build_scene
from world.scene_log import SceneLog

log = logging.getLogger("hrteam.world")

BATCH_WALL = 0.01
MAX_LAG = 0.25
CLEARANCE_EVERY = 8  # simulation steps between checks of whether arms must give way
# An arm does not set out for an object while an arm that goes before it has its hand this close (m) to it.
NEAR_TARGET = 0.2
# The hand tracker samples every hand at this simulated rate; each state repeats its last samples
# (world.hand.TRACK_KEEP).
HAND_TRACK_HZ = 30.0
# State goes out at ``state_hz`` of simulated time, never slower than ``state_hz`` of wall time and never faster
# than this: every teammate, grasp module and the launcher decode each state (40 us) and the router forwards it to
# each. Hand tracking sees the same samples at any --speed all the same: a state carries the last TRACK_KEEP (half
# a simulated second at 30 Hz), more than the simulated time between two states up to --speed 50.
MAX_STATE_HZ = 120.0


@dataclass
class Job:
    """One command being executed by one arm."""

    command: PickPlace
    arm: ArmMotion
    motion: Generator[None, None, MotionResult]
    started: float
    seq: int = 0
    stopping: bool = False
    since: float | None = None  # when it parked, if it set out from there (``Parked``)


@dataclass
class Parked:
    """An arm that has finished its command and waits above where it let go (``WorldSpec.park_s``), then goes
    home (``homing``) unless its robot commands it first."""

    since: float
    homing: Generator[None, None, None] | None = None


class WorldServer:
    """Owns the simulation, the active motions and the bus traffic of the world process."""

    def __init__(
        self, scene: Scene, ik: IKSolver, bus: Bus, track_hz: float = HAND_TRACK_HZ,
        pacer: ScorePacer | None = None, recording: Recording | None = None,
    ) -> None:
        self.scene = scene
        self.recording = recording if recording is not None else Recording.off("world")
        self.ik = ik
        self.bus = bus
        self.jobs: dict[str, Job] = {}
        self.parked: dict[str, Parked] = {}
        self.park_s = scene.scenario.world.park_s
        self.held: set[str] = set()  # robots whose arm gives way this step (world.clearance)
        self._job_seq = itertools.count()
        self.answered: dict[str, PickPlaceResult] = {}
        self.steps = 0
        self.seq = 0
        self.pacer = pacer if pacer is not None else ScorePacer()
        self.held_by: list[str] = []  # grasp modules the pacer holds simulated time for, as last logged
        self.hands: HandController = build_hands(scene)
        self.track_every = max(1, round(1.0 / (track_hz * TIMESTEP)))
        self.scene_log: SceneLog | None = None  # the scene's part of the run's recording, when it is recorded

    @property
    def sim_time(self) -> float:
        return self.steps * TIMESTEP

    def _reply(
        self, cmd: PickPlace, outcome: str, detail: str, pose: Pose | None = None, duration: float = 0.0,
    ) -> None:
        result = PickPlaceResult(
            request_id=cmd.request_id, robot=cmd.robot, object=cmd.object, outcome=outcome,
            detail=detail, object_pose=pose, sim_duration=duration,
        )
        if outcome != "busy":
            self.answered[cmd.request_id] = result
        self.bus.publish(self.bus.keys.world_reply(cmd.robot), result)
        log.info("%s %s %s: %s %s", cmd.request_id, cmd.robot, cmd.object, outcome, detail)
        if self.recording.on:
            level = "INFO" if outcome in ("placed", "stopped") else "DEBUG" if outcome == "busy" else "WARN"
            self.recording.text(world_log(), f"{cmd.request_id} {cmd.robot} {cmd.object}: {outcome} {detail}",
                                level=level, sim_s=self.sim_time)

    def on_command(self, cmd: PickPlace, key: str) -> None:
        if key.rsplit("/", 1)[-1] != cmd.robot:
            log.warning("command on %s names robot %s; ignored", key, cmd.robot)
            return
        if cmd.request_id in self.answered:
            return self.bus.publish(self.bus.keys.world_reply(cmd.robot), self.answered[cmd.request_id])
        running = self.jobs.get(cmd.robot)
        if running is not None and running.command.request_id == cmd.request_id:
            return  # a resent command that is already under way
        if cmd.robot not in self.scene.robots:
            return self._reply(cmd, "rejected", f"no robot {cmd.robot!r}")
        if cmd.object not in self.scene.objects:
            return self._reply(cmd, "rejected", f"no object {cmd.object!r}")
        if float(np.linalg.norm(cmd.grasp.orientation)) < 1e-6:
            return self._reply(cmd, "rejected", "grasp orientation is not a rotation")
        if cmd.robot in self.jobs:
            return self._reply(cmd, "busy", f"executing {self.jobs[cmd.robot].command.request_id}")
        for other, job in self.jobs.items():
            if job.command.object == cmd.object:
                return self._reply(cmd, "busy", f"{cmd.object} is being handled by {other}")
        arm = ArmMotion(self.scene, self.ik, cmd.robot, cmd.object, cmd.grasp, cmd.goal, park=self.park_s > 0)
        parked = self.parked.pop(cmd.robot, None)
        self.jobs[cmd.robot] = Job(cmd, arm, arm.run(via_home=parked is not None), self.sim_time, next(self._job_seq),
                                   since=parked.since if parked is not None else None)
        self.held = self._giving_way()  # before its first step: it may have to wait to set out
        log.info("%s %s %s: started, grasp at %s orientation %s, goal %s", cmd.request_id, cmd.robot, cmd.object,
                 tuple(round(v, 4) for v in cmd.grasp.position), tuple(round(v, 4) for v in cmd.grasp.orientation),
                 tuple(round(v, 3) for v in cmd.goal))

    def on_hand(self, cmd: HandCommand, key: str) -> None:
        if key.rsplit("/", 1)[-1] != cmd.human:
            log.warning("hand command on %s names %s; ignored", key, cmd.human)
            return
        busy = {job.command.object for job in self.jobs.values()}  # a stopping arm still holds or touches it
        for result in self.hands.command(cmd, self.sim_time, busy):
            self._hand_reply(result)

    def _hand_reply(self, result: HandResult) -> None:
        self.bus.publish(self.bus.keys.world_hand_reply(result.human), result)
        log.info("hand %s %s %s: %s %s", result.request_id, result.human, result.action,
                 "ok" if result.ok else "not ok", result.detail)

    def on_stop(self, msg: ArmStop, key: str) -> None:
        """Stop the named robot's current pick-and-place where it is; its command is then answered "stopped"."""
        if key.rsplit("/", 1)[-1] != msg.robot:
            log.warning("stop on %s names robot %s; ignored", key, msg.robot)
            return
        job = self.jobs.get(msg.robot)
        if job is None or job.stopping:
            log.info("stop %s: nothing to stop", msg.robot)
            return
        if msg.request_id is not None and msg.request_id != job.command.request_id:
            log.info("stop %s for %s: executing %s instead; ignored", msg.robot, msg.request_id, job.command.request_id)
            return
        self._stop(job)
        log.info("%s %s %s: stopping", job.command.request_id, msg.robot, job.command.object)

    def on_alive(self, agent: str, alive: bool) -> None:
        """A robot that died mid-motion leaves its arm to the world: stop it (a held object goes back where it was
        picked), so the behavior returns to the team with the object somewhere a teammate can take it. A grasp
        module is waited for from when it comes on the bus until it leaves (``world.pacing``)."""
        module_of = next((r for r in self.scene.robots if grasp_member(r) == agent), None)
        if module_of is not None:
            if alive:
                self.pacer.joined(module_of, self.sim_time, time.monotonic())
            else:
                self.pacer.left(module_of)
        job = self.jobs.get(agent)
        if alive or job is None or job.stopping:
            return
        log.warning(
            "%s left while executing %s on %s; stopping its arm", agent, job.command.request_id, job.command.object,
        )
        self._stop(job)

    @staticmethod
    def _stop(job: Job) -> None:
        """Swap a job's motion for its arm's stop (hold, put a held object back, retreat, home)."""
        stopping = job.arm.stop()
        job.motion.close()
        job.motion = stopping
        job.stopping = True

    def step(self, n: int) -> None:
        cid = self.scene.client
        for _ in range(n):
            if self.hands.hands:
                for result in self.hands.advance(self.sim_time):
                    self._hand_reply(result)
            if (self.jobs or self.parked) and self.steps % CLEARANCE_EVERY == 0:
                self.held = self._giving_way()
            if self.parked:
                self._park_step()
            if self.jobs:
                for robot in list(self.jobs):
                    job = self.jobs[robot]
                    if robot in self.held:
                        continue
                    try:
                        next(job.motion)
                    except StopIteration as stop:
                        del self.jobs[robot]
                        self._finish(job, stop.value)
                    except Exception as exc:  # noqa: BLE001 - one failed motion must not stop the world
                        del self.jobs[robot]
                        log.exception("motion of %s failed", robot)
                        self._reply(
                            job.command, "failed", f"internal error: {exc}", duration=self.sim_time - job.started,
                        )
            p.stepSimulation(physicsClientId=cid)
            self.steps += 1
            if self.hands.hands and self.steps % self.track_every == 0:
                self.hands.record(self.sim_time)

    def _park_step(self) -> None:
        """Parked arms whose wait is over set out for home; homing arms move on unless they give way."""
        for robot, parked in list(self.parked.items()):
            if parked.homing is None:
                if self.sim_time - parked.since < self.park_s:
                    continue
                parked.homing = Arm(self.scene, self.ik, robot).home()
                log.info("%s: parked %.1f s with no command; going home", robot, self.park_s)
            if robot in self.held:
                continue
            try:
                next(parked.homing)
            except StopIteration:
                del self.parked[robot]

    def _giving_way(self) -> set[str]:
        """Which arms hold this step: each near one ranked before it, and each that has yet to set out for an object
        near which the hand of one ranked before it is (two arms working side by side brush and push each other's
        objects). Parked arms, and arms on their way home from a park, rank first (a parked arm stands where the
        others' planners do not see it, so they wait for it to leave, which it does within ``park_s`` and the way
        home); the others in the order their jobs started."""
        ranks: dict[str, tuple[int, float, int]] = {}
        for r, running in self.jobs.items():
            if running.arm.leaving and running.since is not None:
                ranks[r] = (0, running.since, running.seq)
            else:
                ranks[r] = (1, running.started, running.seq)
        ranks.update({r: (0, parked.since, -1) for r, parked in self.parked.items()})
        if len(ranks) < 2:
            return set()
        order = sorted(ranks, key=lambda r: ranks[r])
        held = holding(self.scene.client, [(r, self.scene.robots[r].body) for r in order])
        for robot in held - self.held:
            log.info("%s holds: its arm is near %s's, which goes first", robot, order[0])
        for i, robot in enumerate(order):
            job = self.jobs.get(robot)
            if job is None or job.stopping or job.arm.set_out or job.arm.leaving or robot in held:
                continue
            target = np.asarray(p.getBasePositionAndOrientation(job.arm.obj, physicsClientId=self.scene.client)[0])
            near = next((other for other in order[:i] if self._hand_near(other, target)), None)
            if near is not None:
                held.add(robot)
                if robot not in self.held:
                    log.info("%s waits to set out: %s's hand is near %s", robot, near, job.command.object)
        return held

    def _hand_near(self, robot: str, target: np.ndarray) -> bool:
        return float(np.linalg.norm(np.asarray(self.scene.grasp_frame(robot)[0]) - target)) < NEAR_TARGET

    def _finish(self, job: Job, result: MotionResult) -> None:
        if job.arm.parked:
            self.parked[job.command.robot] = Parked(self.sim_time)
        pose = result.object_pose
        if pose is None and job.command.object in self.scene.objects:
            body = self.scene.objects[job.command.object]
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.scene.client)
            pose = Pose(position=pos, orientation=orn)
        self._reply(job.command, result.outcome, result.detail, pose, self.sim_time - job.started)

    def state(self) -> WorldState:
        objects = {name: Pose(position=pos, orientation=orn) for name, (pos, orn) in self.scene.object_poses().items()}
        effectors = {}
        for name in self.scene.robots:
            pos, orn = self.scene.grasp_frame(name)
            job = self.jobs.get(name)
            working_on = job.command.object if job is not None and not job.stopping else None
            r = self.scene.robots[name]
            joints = [s[0] for s in p.getJointStates(r.body, [*r.arm_joints, *r.finger_joints],
                                                      physicsClientId=self.scene.client)]
            base = None
            if r.mobile is not None:
                at = p.getBasePositionAndOrientation(r.mobile.chassis, physicsClientId=self.scene.client)
                base = Pose(position=at[0], orientation=at[1])
            effectors[name] = EffectorState(pose=Pose(position=pos, orientation=orn), busy=job is not None,
                                            working_on=working_on, retreating=job is not None and job.arm.retreating,
                                            joints=joints, base=base)
        self.seq += 1
        return WorldState(
            seq=self.seq, sim_time=self.sim_time, objects=objects, effectors=effectors, hands=self.hands.poses(),
            hand_track=self.hands.track(), paced_by=self.held_by,
        )

    def on_scores(self, msg: GraspScores, _key: str) -> None:
        self.pacer.scored(msg.robot, msg.sim_time, time.monotonic())

    def _paced(self, target: float, wall: float) -> float:
        """``target`` held back to what the grasp modules' scores allow (``world.pacing``); says when that starts
        and stops holding the world, and for whom."""
        self.pacer.working([r for r, job in self.jobs.items() if not job.arm.retreating], self.sim_time)
        limit = self.pacer.limit(wall)
        holding = self.pacer.holding(self.sim_time, wall, TIMESTEP) if limit is not None and target >= limit else []
        if holding != self.held_by:
            if holding:
                log.info("simulated time waits at %.2fs for the grasp scores of %s", self.sim_time, ", ".join(holding))
            self.held_by = holding
        return target if limit is None else min(target, limit)

    def _publish_state(self) -> None:
        self.bus.publish(self.bus.keys.world_state(), self.state(), reliable=False)
        if self.scene_log is not None:
            self.scene_log.sample(self.sim_time)

    async def loop(self, speed: float, state_hz: float) -> None:
        """Advance simulated time ``speed`` times as fast as wall time (never past what the grasp scores allow),
        publishing state at ``state_hz``. A lag of up to ``MAX_LAG`` wall seconds is caught up, not skipped."""
        period = 1.0 / min(MAX_STATE_HZ, max(state_hz, state_hz * speed))
        t0 = time.monotonic()
        sim0 = self.sim_time
        next_state = t0
        while True:
            now = time.monotonic()
            free = sim0 + (now - t0) * speed
            target = self._paced(free, now)
            if target < free:  # held: time owed while held is not caught up later
                t0, sim0 = now, max(target, self.sim_time)
            due = int((target - self.sim_time) / TIMESTEP)
            if due * TIMESTEP > MAX_LAG * speed:
                t0, sim0 = now, self.sim_time
                due = max(1, int(BATCH_WALL * speed / TIMESTEP))
            batch_end = now + BATCH_WALL
            while due > 0 and time.monotonic() < batch_end:
                k = min(due, 8)
                self.step(k)
                due -= k
            now = time.monotonic()
            if now >= next_state:
                self._publish_state()
                next_state = max(next_state + period, now)
            wait = min(next_state - now, TIMESTEP / speed if due <= 0 else 0.0)
            await asyncio.sleep(max(0.0, wait))


def _connect(gui: bool) -> int:
    if gui:
        if os.environ.get("DISPLAY"):
            return p.connect(p.GUI)
        log.warning("--gui asked for but no DISPLAY is set; running headless (DIRECT)")
    return p.connect(p.DIRECT)


async def run(
    scenario: Scenario, bus_config: BusConfig, team: str, speed: float = 1.0, gui: bool = False,
    state_hz: float = 30.0, seed: int = 0, recording: Recording | None = None,
) -> int:
    """Serve the world of ``scenario`` to ``team`` until SIGTERM/SIGINT or cancellation; returns 0."""

    async def start(shell: Shell) -> int:
        shell.on_close(lambda: log.info("world stopped"))
        np.random.seed(seed)
        client = _connect(gui)
        shell.on_close(lambda: _disconnect(client))
        scene = build_scene(scenario, client)
        ik = IKSolver(scene)
        shell.on_close(ik.close)
        bus = shell.bus
        server = WorldServer(scene, ik, bus, track_hz=state_hz, recording=shell.recording)
        if shell.recording.on:
            server.scene_log = SceneLog(scene, server.hands, shell.recording)
            server.scene_log.statics()
        bus.subscribe(bus.keys.world_commands(), PickPlace, server.on_command)
        bus.subscribe(bus.keys.world_hands(), HandCommand, server.on_hand)
        bus.subscribe(bus.keys.world_stops(), ArmStop, server.on_stop)
        bus.subscribe(bus.keys.grasp_scores_all(), GraspScores, server.on_scores)
        bus.watch_alive(server.on_alive)
        log.info("world up: %d objects, robots %s, hands %s, speed %.1fx", len(scene.objects), scene.robot_names,
                 list(server.hands.hands), speed)
        await server.loop(speed, state_hz)
        return 0

    return await Shell(bus_config, team, WORLD, alive=True, recording=recording).run(start)


def _disconnect(client: int) -> None:
    try:
        p.disconnect(client)
    except p.error:
        pass
