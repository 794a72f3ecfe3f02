"""The world server process: one pybullet simulation stepped against wall-clock time, exposed over the bus.

It publishes ``WorldState`` at a steady wall-clock rate and executes ``PickPlace`` commands as real arm
motion (``world.motion``), several arms at once, replying with what the physics saw.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import time
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
import pybullet as p

from bus.config import BusConfig
from bus.messages import EffectorState, PickPlace, PickPlaceResult, Pose, WorldState
from bus.session import Bus
from scenarios.schema import Scenario, load_scenario
from world.motion import IKSolver, MotionResult, pick_and_place
from world.scene import TIMESTEP, Scene, build_scene

log = logging.getLogger("hrteam.world")

BATCH_WALL = 0.01
MAX_LAG = 0.25


@dataclass
class Job:
    """One command being executed by one arm."""

    command: PickPlace
    motion: Generator[None, None, MotionResult]
    started: float


class WorldServer:
    """Owns the simulation, the active motions and the bus traffic of the world process."""

    def __init__(self, scene: Scene, ik: IKSolver, bus: Bus) -> None:
        self.scene = scene
        self.ik = ik
        self.bus = bus
        self.jobs: dict[str, Job] = {}
        self.steps = 0
        self.seq = 0

    @property
    def sim_time(self) -> float:
        return self.steps * TIMESTEP

    def _reply(self, cmd: PickPlace, outcome: str, detail: str, pose: Pose | None = None, duration: float = 0.0) -> None:
        result = PickPlaceResult(
            request_id=cmd.request_id, robot=cmd.robot, object=cmd.object, outcome=outcome,  # type: ignore[arg-type]
            detail=detail, object_pose=pose, sim_duration=duration,
        )
        self.bus.publish(self.bus.keys.world_reply(cmd.robot), result)
        log.info("%s %s %s: %s %s", cmd.request_id, cmd.robot, cmd.object, outcome, detail)

    def on_command(self, cmd: PickPlace, key: str) -> None:
        if key.rsplit("/", 1)[-1] != cmd.robot:
            log.warning("command on %s names robot %s; ignored", key, cmd.robot)
            return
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
        motion = pick_and_place(self.scene, self.ik, cmd.robot, cmd.object, cmd.grasp, cmd.goal)
        self.jobs[cmd.robot] = Job(cmd, motion, self.sim_time)
        log.info("%s %s %s: started", cmd.request_id, cmd.robot, cmd.object)

    def step(self, n: int) -> None:
        cid = self.scene.client
        for _ in range(n):
            if self.jobs:
                for robot in list(self.jobs):
                    job = self.jobs[robot]
                    try:
                        next(job.motion)
                    except StopIteration as stop:
                        del self.jobs[robot]
                        self._finish(job, stop.value)
                    except Exception as exc:  # noqa: BLE001 - one failed motion must not stop the world
                        del self.jobs[robot]
                        log.exception("motion of %s failed", robot)
                        self._reply(job.command, "failed", f"internal error: {exc}", duration=self.sim_time - job.started)
            p.stepSimulation(physicsClientId=cid)
            self.steps += 1

    def _finish(self, job: Job, result: MotionResult) -> None:
        self._reply(job.command, result.outcome, result.detail, result.object_pose, self.sim_time - job.started)

    def state(self) -> WorldState:
        cid = self.scene.client
        objects = {}
        for name, body in self.scene.objects.items():
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            objects[name] = Pose(position=pos, orientation=orn)
        effectors = {}
        for name, robot in self.scene.robots.items():
            s = p.getLinkState(robot.body, robot.grasp_link, computeForwardKinematics=True, physicsClientId=cid)
            effectors[name] = EffectorState(pose=Pose(position=s[4], orientation=s[5]), busy=name in self.jobs)
        self.seq += 1
        return WorldState(seq=self.seq, sim_time=self.sim_time, objects=objects, effectors=effectors)

    async def loop(self, speed: float, state_hz: float) -> None:
        """Advance simulated time ``speed`` times as fast as wall time, publishing state at ``state_hz``."""
        period = 1.0 / state_hz
        t0 = time.monotonic()
        sim0 = self.sim_time
        next_state = t0
        while True:
            now = time.monotonic()
            target = sim0 + (now - t0) * speed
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
                self.bus.publish(self.bus.keys.world_state(), self.state(), reliable=False)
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
    state_hz: float = 30.0, seed: int = 0,
) -> int:
    """Serve the world of ``scenario`` to ``team`` until SIGTERM/SIGINT or cancellation; returns 0."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    installed: list[int] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            pass
    np.random.seed(seed)
    bus = Bus(bus_config, team)
    client: int | None = None
    ik: IKSolver | None = None
    try:
        bus.open()
        bus.declare_alive("world")
        client = _connect(gui)
        scene = build_scene(scenario, client)
        ik = IKSolver(scene)
        server = WorldServer(scene, ik, bus)
        bus.subscribe(bus.keys.world_commands(), PickPlace, server.on_command)
        log.info("world up: %d objects, robots %s, speed %.1fx", len(scene.objects), scene.robot_names, speed)
        stepping = asyncio.create_task(server.loop(speed, state_hz))
        waiting = asyncio.create_task(stop.wait())
        try:
            done, _ = await asyncio.wait({stepping, waiting}, return_when=asyncio.FIRST_COMPLETED)
            if stepping in done:
                stepping.result()
        finally:
            for task in (stepping, waiting):
                task.cancel()
            await asyncio.gather(stepping, waiting, return_exceptions=True)
    except asyncio.CancelledError:
        pass
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
        if ik is not None:
            ik.close()
        if client is not None:
            try:
                p.disconnect(client)
            except p.error:
                pass
        bus.close()
        log.info("world stopped")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="hrteam world server")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--team", default="default")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--state-hz", type=float, default=30.0)
    ap.add_argument("--gui", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    scenario = load_scenario(args.scenario)
    config = BusConfig(listen=tuple(args.listen), connect=tuple(args.connect))
    return asyncio.run(run(scenario, config, args.team, speed=args.speed, gui=args.gui, state_hz=args.state_hz))


if __name__ == "__main__":
    raise SystemExit(main())
