"""The head camera a grasp module renders from the world's states (``world.mirror``), when it renders, and the
world pacing simulated time to the grasp scores (``world.pacing``), in pure form and with real processes."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from bus.config import BusConfig, loopback_endpoint
from bus.messages import GraspScores, PickPlace, PickPlaceResult, WorldState
from bus.session import Bus
from grasping.module import HeadCamera
from grasping.nominal import nominal_grasp
from scenarios.goals import rest_height
from scenarios.schema import load_scenario, resolve
from tests.conftest import Procs
from tests.in_process import served_world
from world.camera import render_head_camera
from world.mirror import SceneMirror, view_change
from world.pacing import SCORE_STALE_SIM_S, ScorePacer, max_frame_period
from world.server import WorldServer

SCENARIO_PATH = resolve("multi-robot-1")
SCENARIO = load_scenario(SCENARIO_PATH)


@pytest.fixture
def world() -> Iterator[WorldServer]:
    with served_world(SCENARIO, "mirror-test") as server:
        yield server


def _bend(server: WorldServer, robot: str, joints: tuple[float, ...]) -> None:
    r = server.scene.robots[robot]
    for j, q in zip(r.arm_joints, joints, strict=True):
        p.resetJointState(r.body, j, q, physicsClientId=server.scene.client)


def test_the_mirror_draws_objects_and_arms_where_the_world_has_them(world: WorldServer) -> None:
    """Posed from a state, the mirror's frame shows each object on the pixels the world's own frame shows it (the
    arms' collision meshes differ from their visual ones by millimetres, which only the arm's pixels see)."""
    cup = world.scene.objects["cup"]
    p.resetBasePositionAndOrientation(cup, (0.45, 0.05, world.scene.table_top + 0.045), (0, 0, 0, 1),
                                      physicsClientId=world.scene.client)
    _bend(world, "baxter", (0.6, 0.3, 0.0, -1.8, 0.0, 2.0, 0.785))
    state = world.state()
    mirror = SceneMirror(SCENARIO)
    try:
        for robot in ("pr2", "baxter"):
            spec = SCENARIO.robot(robot).camera
            header, depth, seg = mirror.render(robot, 1, state, spec)
            _, true_depth, true_seg = render_head_camera(world.scene, robot, 1, 0.0, spec)
            labels = {int(k): v for k, v in header.labels.items()}
            mine = np.isin(seg, list(labels))
            truth = np.isin(true_seg, [world.scene.objects[n] for n in labels.values()])
            assert truth.sum() > 500
            assert (mine & truth).sum() / truth.sum() > 0.97, robot
            both = mine & truth
            assert np.median(np.abs(depth[both] - true_depth[both])) < 1e-3
            arm = world.scene.robots["baxter"].body
            assert ((seg == arm) == (true_seg == arm)).mean() > 0.98, f"{robot} does not see baxter's arm as it is"
        before = state
        _bend(world, "baxter", (0.0, -0.5, 0.0, -2.2, 0.0, 1.75, 0.785))
        after = world.state()
        assert view_change(before, before) == 0.0 and view_change(before, after) > 0.1
        _, _, seg_after = mirror.render("pr2", 2, after, SCENARIO.robot("pr2").camera)
        assert not np.array_equal(seg_after, mirror.render("pr2", 3, before, SCENARIO.robot("pr2").camera)[2])
    finally:
        mirror.close()


def test_a_head_camera_frames_when_due_and_renders_only_what_moved(world: WorldServer) -> None:
    spec = SCENARIO.robot("pr2").camera.model_copy(update={"hz": 0.2})  # slower than the pacer allows
    camera = HeadCamera(SCENARIO, "pr2", spec)
    try:
        assert camera.period == max_frame_period() < 5.0
        world.step(480)  # objects just set down settle for a second
        state = world.state()
        assert camera.due(state) and not camera.still(state)
        camera.render(state)
        world.step(120)
        assert not camera.due(world.state())
        world.step(144)
        still = world.state()
        assert camera.due(still) and camera.still(still), "nothing moved, yet the camera would render"
        world.step(264)
        _bend(world, "pr2", (0.3, -0.4, 0.0, -2.0, 0.0, 1.75, 0.785))  # (its motors would take it home if stepped)
        moved = world.state()
        assert camera.due(moved) and not camera.still(moved)
    finally:
        camera.close()


def test_the_pacer_holds_the_world_to_the_oldest_engaged_module() -> None:
    pacer = ScorePacer(stale_sim_s=2.0, hung_wall_s=10.0)
    assert pacer.limit(0.0) is None
    pacer.scored("pr2", 5.0, wall=100.0)
    pacer.scored("baxter", 3.0, wall=100.0)
    assert pacer.limit(101.0) == 5.0 and pacer.holding(5.0, 101.0, 0.01) == ["baxter"]
    assert pacer.holding(4.995, 101.0, 0.01) == ["baxter"], "a step short of the bound, the next step is held"
    assert pacer.holding(4.985, 101.0, 0.01) == []
    pacer.scored("baxter", 2.0, wall=102.0)  # an older frame's scores arriving late do not set it back
    assert pacer.limit(102.0) == 5.0
    assert pacer.engaged(111.0) == {"baxter": 3.0}, "a module silent for over 10 s (hung) still holds the world"
    pacer.scored("pr2", 9.0, wall=111.5)
    assert pacer.engaged(111.8) == {"baxter": 3.0, "pr2": 9.0}
    pacer.left("baxter")
    assert pacer.limit(111.8) == 11.0 and pacer.holding(10.0, 111.8, 0.01) == []
    assert pacer.limit(130.0) is None
    pacer.joined("tiago", 20.0, wall=130.0)
    pacer.joined("tiago", 25.0, wall=131.0)  # already waited on: joining again changes nothing
    assert pacer.limit(131.0) == 22.0, "a module that came on the bus is not waited on before its first scores"
    assert SCORE_STALE_SIM_S >= 2 * max_frame_period()


def test_the_pacer_waits_on_no_module_whose_robot_is_at_work() -> None:
    pacer = ScorePacer(stale_sim_s=2.0, hung_wall_s=10.0)
    pacer.scored("pr2", 5.0, wall=100.0)
    pacer.scored("baxter", 6.0, wall=100.0)
    pacer.working(["pr2"], 5.5)
    assert pacer.engaged(100.5) == {"baxter": 6.0} and pacer.limit(100.5) == 8.0, "pr2 decides nothing: not waited on"
    pacer.scored("baxter", 10.5, wall=101.0)
    assert pacer.limit(101.0) == 12.5, "the world runs beyond pr2's scores while its arm works"
    pacer.working([], 12.0)  # pr2's arm begins to retreat at 12.0
    assert pacer.engaged(101.0) == {"baxter": 10.5, "pr2": 12.0}, "waited on again, as if it had scored then"
    assert pacer.limit(101.0) == 12.5 and pacer.holding(12.5, 101.0, 0.01) == ["baxter"]
    pacer.scored("pr2", 9.0, wall=101.5)  # a frame from before its work, late: no older than the retreat's start
    pacer.scored("baxter", 13.0, wall=101.5)
    assert pacer.limit(101.5) == 14.0 and pacer.holding(14.0, 101.5, 0.01) == ["pr2"]
    pacer.working(["baxter"], 13.5)
    pacer.working(["baxter"], 14.0)  # still at work: nothing changes
    assert pacer.engaged(101.5) == {"pr2": 12.0}


@pytest.mark.timeout(120)
async def test_the_world_waits_for_a_stopped_grasp_module_and_a_still_table_costs_no_render(procs: Procs) -> None:
    """World and pr2's grasp module as processes: on a still table the module's scores keep coming at one per
    simulated second from hardly any rendering; SIGSTOP the module and simulated time stops at the staleness bound
    of its newest scores, until the module's bus lease runs out (a hung module must not stop the team)."""
    endpoint, team = loopback_endpoint(), "pacetest"
    log_path = f"/tmp/hrteam-pacetest-{os.getpid()}.log"
    with open(log_path + ".world", "w") as wout:
        procs.python("-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint, "--team", team, "--speed", "4",
                     "-v", stdout=wout, stderr=wout)
    with open(log_path, "w") as out:
        module = procs.python("-m", "cli", "grasp", "pr2", str(SCENARIO_PATH), "--connect", endpoint, "--team", team,
                              "-v", stdout=out, stderr=out)
    bus = Bus(BusConfig(connect=(endpoint,)), team)
    states: list[tuple[float, float]] = []  # (wall, sim)
    scores: list[GraspScores] = []
    try:
        bus.open()
        bus.subscribe(bus.keys.world_state(), WorldState, lambda m, _k: states.append((time.monotonic(), m.sim_time)))
        bus.subscribe(bus.keys.grasp_scores("pr2"), GraspScores, lambda m, _k: scores.append(m))

        async def until(cond, timeout: float, what: str) -> None:  # noqa: ANN001
            deadline = time.monotonic() + timeout
            while not cond():
                assert module.poll() is None, open(log_path).read()[-2000:]
                assert time.monotonic() < deadline, what
                await asyncio.sleep(0.05)

        await until(lambda: len(scores) >= 3, 90, "no scores from the grasp module")
        n0, t0 = len(scores), time.monotonic()
        await asyncio.sleep(3.0)
        window = scores[n0:]
        sims = [m.sim_time for m in window]
        assert len(window) >= 4 and all(0.9 < b - a < 1.6 for a, b in zip(sims, sims[1:], strict=False)), sims
        rendered = sum(" frame " in line and " ms, " in line for line in open(log_path))
        assert rendered < len(scores) / 2, f"{rendered} of {len(scores)} scores rendered on a still table"
        gaps = np.diff([w for w, _ in states if w >= t0])
        assert len(gaps) > 30 and gaps.max() < 0.4, f"state gaps up to {gaps.max():.3f} s"

        os.kill(module.pid, signal.SIGSTOP)
        try:
            newest = scores[-1].sim_time
            await asyncio.sleep(1.2)  # less than the bus lease (2 s), after which the module counts as gone
            held = states[-1][1]
            assert held <= max(s.sim_time for s in scores) + SCORE_STALE_SIM_S + 0.05
            assert held >= newest + SCORE_STALE_SIM_S - 0.5, "the world stopped short of the staleness bound"
            await asyncio.sleep(0.5)
            assert states[-1][1] == pytest.approx(held, abs=1e-6), "simulated time ran on without fresh scores"
            await until(lambda: states[-1][1] > held + 2.0, 30, "the world waits for a module gone from the bus")
        finally:
            os.kill(module.pid, signal.SIGCONT)
    finally:
        bus.close()
        for path in (log_path, log_path + ".world"):
            os.unlink(path)


@pytest.mark.timeout(120)
async def test_a_grasp_module_without_a_camera_is_not_waited_for(procs: Procs) -> None:
    """A module with its camera at 0 frames a second publishes no scores; it stays off the bus's liveliness, so
    simulated time runs on at the asked speed instead of stopping at the staleness bound for ``HUNG_WALL_S``."""
    endpoint, team = loopback_endpoint(), "blindtest"
    log_path = f"/tmp/hrteam-blindtest-{os.getpid()}.log"
    procs.python("-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint, "--team", team, "--speed", "4",
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open(log_path, "w") as out:
        module = procs.python("-m", "cli", "grasp", "baxter", str(SCENARIO_PATH), "--connect", endpoint, "--team",
                              team, "--camera-hz", "0", "-v", stdout=out, stderr=out)
    bus = Bus(BusConfig(connect=(endpoint,)), team)
    sims: list[float] = []
    try:
        bus.open()
        bus.subscribe(bus.keys.world_state(), WorldState, lambda m, _k: sims.append(m.sim_time))
        deadline = time.monotonic() + 60
        while "up (" not in open(log_path).read():
            assert module.poll() is None and time.monotonic() < deadline, open(log_path).read()[-2000:]
            await asyncio.sleep(0.05)
        assert "no scores will be published" in open(log_path).read()
        await asyncio.sleep(0.5)
        start = sims[-1]
        await asyncio.sleep(2.0)
        assert sims[-1] - start > SCORE_STALE_SIM_S + 2.0, f"simulated time {start:.1f} -> {sims[-1]:.1f} s"
    finally:
        bus.close()
        os.unlink(log_path)


LOSSY_WINDOW_WALL_S = 5.0  # at 40 % loss, 20 scores published in it: a loss in its first half all but certain


@pytest.mark.timeout(120)
async def test_a_world_waiting_on_lost_scores_gets_them_again_at_once(procs: Procs) -> None:
    """pr2's module loses 40 % of what it publishes: each lost scores message would leave the world at the staleness
    bound, short of the module's next frame, until the module counted as hung (``HUNG_WALL_S``); the world's states
    say whom it waits on and the module resends, so simulated time never stands for more than a moment."""
    endpoint, team = loopback_endpoint(), "losttest"
    procs.python("-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint, "--team", team, "--speed", "4",
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    module = procs.python("-m", "cli", "grasp", "pr2", str(SCENARIO_PATH), "--connect", endpoint, "--team", team,
                          "--loss", "0.4", "--seed", "3", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bus = Bus(BusConfig(connect=(endpoint,)), team)
    states: list[tuple[float, float, bool]] = []  # (wall, sim, the world waits on pr2)
    scores: list[float] = []
    try:
        bus.open()
        bus.subscribe(bus.keys.world_state(), WorldState,
                      lambda m, _k: states.append((time.monotonic(), m.sim_time, "pr2" in m.paced_by)))
        bus.subscribe(bus.keys.grasp_scores("pr2"), GraspScores, lambda m, _k: scores.append(m.sim_time))
        deadline = time.monotonic() + 90
        while len(scores) < 2:
            assert module.poll() is None and time.monotonic() < deadline, "no scores from the grasp module"
            await asyncio.sleep(0.05)
        t0 = time.monotonic()
        await asyncio.sleep(LOSSY_WINDOW_WALL_S)
        window = [s for s in states if s[0] >= t0]
        assert any(waited for _, _, waited in window), "the world never waited on pr2: nothing was lost"
        stood, since = 0.0, window[0]
        for state in window[1:]:
            if state[1] > since[1] + 1e-9:
                since = state
            stood = max(stood, state[0] - since[0])
        assert stood < 1.5, f"simulated time stood for {stood:.1f} s of wall time"
        assert window[-1][1] - window[0][1] > LOSSY_WINDOW_WALL_S * 4 * 0.5, "under half the asked speed"
    finally:
        bus.close()


@pytest.mark.timeout(120)
async def test_a_module_renders_nothing_while_its_arm_works_and_the_world_runs_on(procs: Procs) -> None:
    """World and pr2's grasp module as processes; the test commands pr2's arm as its robot would. While the arm
    executes the command (not yet retreating) the module publishes no new scores and the world runs more than the
    staleness bound past its newest ones; from the retreat on new frames come, and scores within the bound of the
    command's end arrive (what the robot waits for before it decides again)."""
    endpoint, team = loopback_endpoint(), "busytest"
    procs.python("-m", "cli", "world", str(SCENARIO_PATH), "--listen", endpoint, "--team", team, "--speed", "4",
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    module = procs.python("-m", "cli", "grasp", "pr2", str(SCENARIO_PATH), "--connect", endpoint, "--team", team,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bus = Bus(BusConfig(connect=(endpoint,)), team)
    states: list[WorldState] = []
    scores: list[GraspScores] = []
    results: list[PickPlaceResult] = []
    try:
        bus.open()
        bus.subscribe(bus.keys.world_state(), WorldState, lambda m, _k: states.append(m))
        bus.subscribe(bus.keys.grasp_scores("pr2"), GraspScores, lambda m, _k: scores.append(m))
        bus.subscribe(bus.keys.world_reply("pr2"), PickPlaceResult, lambda m, _k: results.append(m))
        deadline = time.monotonic() + 90
        while len(scores) < 2:
            assert module.poll() is None and time.monotonic() < deadline, "no scores from the grasp module"
            await asyncio.sleep(0.05)
        pr2 = next(t for t in SCENARIO.teammates if t.name == "pr2")
        cup = states[-1].objects["cup"]
        spec = SCENARIO.objects["cup"]
        grasp = nominal_grasp(cup.position, cup.orientation, spec, pr2.gripper, pr2.base)
        goal = (spec.goal[0], spec.goal[1], rest_height(SCENARIO, "cup"))
        bus.publish(bus.keys.world_command("pr2"),
                    PickPlace(request_id="pr2-t1", robot="pr2", object="cup", grasp=grasp, goal=goal))
        while not (results and not states[-1].effectors["pr2"].busy):
            assert time.monotonic() < deadline + 30, "the command never ended"
            await asyncio.sleep(0.05)  # its reply, then a state that shows the arm idle
        assert results[0].outcome == "placed", results[0]
        working = [s for s in states if s.effectors["pr2"].busy and not s.effectors["pr2"].retreating]
        retreat = next((s.sim_time for s in states if s.effectors["pr2"].retreating), None)
        assert retreat is not None, "no state showed the arm retreating"
        assert working and retreat > working[0].sim_time
        before = max(m.sim_time for m in scores if m.sim_time <= working[0].sim_time + 1e-9)
        during = [m for m in scores if working[0].sim_time < m.sim_time < retreat]
        assert during == [], f"frames of {[m.sim_time for m in during]} while the arm worked"
        assert max(s.sim_time for s in working) > before + SCORE_STALE_SIM_S, "the world waited on the busy module"
        end = next(s.sim_time for s in states if s.sim_time > retreat and not s.effectors["pr2"].busy)
        while not any(m.sim_time >= end - SCORE_STALE_SIM_S for m in scores):
            assert time.monotonic() < deadline + 60, "no scores within the bound of the command's end"
            await asyncio.sleep(0.05)
        assert any(retreat <= m.sim_time for m in scores), "no frame from the retreat on"
    finally:
        bus.close()
