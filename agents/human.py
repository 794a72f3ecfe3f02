"""A person at the table as its own process: a simulated (or, with ``--interactive``, a real) human teammate,
played from the terminal (``Console``) or, with ``--web``, from the dashboard (``agents.web_person``).

The person knows the task (its own ``TaskTree``) and learns what the robots do only from what a person can see:
the robots' ``PeerStatus`` (which object a robot goes for, what it has done) and the world (objects arriving at
their goals). It never tells the robots its plan: no status, no claims. It moves its hand in the world with
``HandCommand``s, answers the robots' questions, and publishes its true state on ``keys.truth`` for evaluation.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import os
import sys
import threading
import time
import zlib
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from agents.human_policy import (
    Choice,
    Decision,
    answer,
    carry_path,
    choose,
    clearance_lift,
    reach_path,
    reaction_delay,
)
from agents.peer import apply_status
from agents.tree import TaskTree
from agents.tree_log import TreeLog
from agents.web_person import WebPlayer
from bus.config import BusConfig
from bus.lifecycle import Shell
from bus.messages import DialogAnswer, HandCommand, HandResult, HumanTruth, PeerStatus, Question, WorldState
from bus.recording import Recording, dialog_log, true_intent
from bus.session import Bus
from bus.vocabulary import TruthState
from scenarios.goals import at_goal, goal_miss, tilt_deg
from scenarios.schema import HAND_SIZE, HumanSpec, Scenario
from world.geometry import half_height

log = logging.getLogger("hrteam.human")

HAND_HALF = HAND_SIZE[2] / 2.0
GRASP_GAP = 0.01
PLACE_GAP = 0.005
REACH_MIN_LIFT = 0.04
CARRY_MIN_LIFT = 0.06
SETTLE_SIM_S = 0.15
TAKEN_HOLD_SIM_S = 10.0
DISPLACED = 0.04
AT_GOAL_Z = 0.02
WORLD_WAIT_WALL_S = 30.0
ROBOTS_WAIT_WALL_S = 60.0
WORLD_SILENT_WALL_S = 15.0
ROBOT_ON_PATIENCE_SIM_S = 60.0  # simulated s a scripted step waits for a robot to set out for its object (after_robot)
COMMAND_MARGIN_WALL_S = 60.0
IDLE_POLL_WALL_S = 0.25
# How long a person's hand waits at an object for a stopping robot to let go of it (simulated seconds).
LET_GO_WAIT_SIM_S = 8.0
LET_GO_POLL_SIM_S = 0.2


class GaveUp(Exception):
    """The person stopped playing (stdin closed in interactive mode, or the world went away)."""


class Interrupted(Exception):
    """The current behavior ended early: conceded to a robot, done by someone else, or its object moved away."""

    def __init__(self, why: str, conceded: bool = False) -> None:
        super().__init__(why)
        self.conceded = conceded


class Phase(enum.Enum):
    """Where a placement stands; it sets how the person answers a robot's question about the object."""

    REACHING = "reaching"  # asked now, the person decides (and may concede)
    GRASPING = "grasping"  # from here on the hand is on the object: "I continue"
    CARRYING = "carrying"
    RETRACTING = "retracting"  # placed, the hand going back to rest
    WITHDRAWING = "withdrawing"  # stopped: "take it"


@dataclass
class Doing:
    """The behavior the person is on right now and where it stands."""

    choice: Choice
    start_pose: np.ndarray  # where the object stood when the reach began
    phase: Phase = Phase.REACHING
    interrupt: asyncio.Event = field(default_factory=asyncio.Event)
    why: str = ""
    conceded: bool = False
    hesitating: bool = False  # the hand stopped mid-reach while the person answers a question
    resumed: asyncio.Event = field(default_factory=asyncio.Event)

    def on(self, node: str) -> bool:
        return self.choice.node == node

    @property
    def holding(self) -> bool:
        """The hand is on the object (grasping or carrying it)."""
        return self.phase in (Phase.GRASPING, Phase.CARRYING)


class Console:
    """Lines from stdin as an asyncio queue (``None`` on end of file), read without blocking the event loop."""

    def __init__(self, stream: TextIO, out: TextIO) -> None:
        self.stream = stream
        self.out = out
        self.queue: asyncio.Queue[str | None] = asyncio.Queue()
        self._loop = asyncio.get_running_loop()
        self._buf = b""
        self._fd: int | None = None
        try:
            fd = stream.fileno()
            self._loop.add_reader(fd, self._readable)  # pipes and terminals; regular files fall back to a thread
            self._fd = fd
        except (OSError, ValueError, AttributeError):
            threading.Thread(target=self._pump, daemon=True, name="stdin").start()

    def _readable(self) -> None:
        assert self._fd is not None
        try:
            chunk = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        if not chunk:
            if self._buf:
                self.queue.put_nowait(self._buf.decode(errors="replace"))
                self._buf = b""
            self.queue.put_nowait(None)
            self.close()
            return
        self._buf += chunk
        *lines, self._buf = self._buf.split(b"\n")
        for line in lines:
            self.queue.put_nowait(line.decode(errors="replace"))

    def _pump(self) -> None:
        for line in self.stream:
            self._loop.call_soon_threadsafe(self.queue.put_nowait, line.rstrip("\n"))
        self._loop.call_soon_threadsafe(self.queue.put_nowait, None)

    def say(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    async def line(self) -> str | None:
        return await self.queue.get()

    def close(self) -> None:
        if self._fd is not None:
            try:
                self._loop.remove_reader(self._fd)
            except (ValueError, RuntimeError):
                pass
            self._fd = None


class Human:
    """One person: their tree of the task, what they see, their hand, their answers."""

    def __init__(
        self, scenario: Scenario, spec: HumanSpec, bus: Bus, seed: int, console: Console | None = None,
        recording: Recording | None = None,
        web: WebPlayer | None = None,
    ) -> None:
        self.scenario = scenario
        self.spec = spec
        self.name = spec.name
        self.policy = spec.policy
        self.bus = bus
        self.keys = bus.keys
        self.console = console
        self.web = web  # played from the dashboard: choices and answers are its clicks
        self.tree = TaskTree.from_spec(scenario.task)
        self.rng = np.random.default_rng([seed, zlib.crc32(spec.name.encode())])
        self.robots = {t.name for t in scenario.teammates}
        self.robots_wait = ROBOTS_WAIT_WALL_S
        self.state: WorldState | None = None
        self.last_state_wall = 0.0
        self.changed = asyncio.Event()
        self.rest: np.ndarray | None = None
        self.doing: Doing | None = None
        self.taken: dict[str, float] = {}
        self.step = 0
        self.answered: dict[str, Decision] = {}
        self.question_lock = asyncio.Lock()
        self.pending: dict[str, asyncio.Future[HandResult]] = {}
        self.n_commands = 0
        self.last_status: dict[str, int] = {}
        self.gave_up = False
        self.tasks: set[asyncio.Task] = set()
        self.recording = recording if recording is not None else Recording.off(spec.name)
        self.tree_log = TreeLog(self.recording, spec.name, self.tree)  # the person's tree as they see it

    # ------------------------------------------------------------------ wiring
    def connect(self) -> None:
        k = self.keys
        self.bus.subscribe(k.world_state(), WorldState, self._on_state)
        self.bus.subscribe(k.world_hand_reply(self.name), HandResult, self._on_hand)
        self.bus.subscribe(k.statuses(), PeerStatus, self._on_status)
        self.bus.watch_alive(self._on_alive)
        self.bus.subscribe(k.question(self.name), Question, self._on_question)
        self.bus.declare_alive(self.name)

    @property
    def sim_time(self) -> float:
        return self.state.sim_time if self.state is not None else 0.0

    def truth(self, state: TruthState, choice: Choice | None = None) -> None:
        msg = HumanTruth(
            human=self.name, node=choice.node if choice else None, object=choice.object if choice else None,
            state=state, wall_time=time.time(), sim_time=self.sim_time,
        )
        self.bus.publish(self.keys.truth(self.name), msg)
        log.info("%s %s %s", self.name, state, choice.node if choice else "")
        self.recording.text(true_intent(self.name), f"{state} {choice.node if choice else ''}".strip(),
                            sim_s=self.sim_time)
        if self.recording.on:
            self.tree_log.graph(self.sim_time)

    # ------------------------------------------------------------------ what the person sees
    def _on_state(self, msg: WorldState, _key: str) -> None:
        if self.state is not None and msg.seq <= self.state.seq and msg.sim_time <= self.state.sim_time:
            return
        self.state = msg
        self.last_state_wall = time.monotonic()
        if self.rest is None and self.name in msg.hands:
            self.rest = np.asarray(msg.hands[self.name].position, float)
        self._see_goals(msg)
        self._check_doing()
        self.changed.set()

    def _see_goals(self, msg: WorldState) -> None:
        """An object resting at its goal, not in the person's own hand, counts as placed by whoever is nearest."""
        for name, b in self.tree.behaviors.items():
            if b.done or b.object not in msg.objects:
                continue
            if self.doing is not None and self.doing.choice.node == name:
                continue  # the person's own placement is recorded by the person
            if b.working_by in self.robots:
                continue  # a robot still holds it while setting it down; its status will say when it is done
            pose = msg.objects[b.object]
            pos = pose.position
            if at_goal(self.scenario, b.object, pos, pose.orientation, z_tol=AT_GOAL_Z):
                who = b.working_by or self._nearest(msg, pos)
                self.tree.set_done(name, who)
                log.info("%s sees %s at its goal (by %s)", self.name, b.object, who)

    def _nearest(self, msg: WorldState, pos: tuple[float, float, float]) -> str:
        best, dist = "someone", 0.35
        for robot, eff in msg.effectors.items():
            d = float(np.linalg.norm(np.subtract(eff.pose.position, pos)))
            if d < dist:
                best, dist = robot, d
        return best

    def _on_alive(self, agent: str, alive: bool) -> None:
        if agent in self.robots and not alive:
            self.last_status.pop(agent, None)  # a restarted robot counts its status clock from 0 again

    def _on_status(self, msg: PeerStatus, _key: str) -> None:
        peer = msg.agent
        if peer not in self.robots or msg.clock < self.last_status.get(peer, -1):
            return
        self.last_status[peer] = msg.clock
        apply_status(self.tree, msg)
        self._check_doing()
        self.changed.set()
        if self.recording.on:
            self.tree_log.graph(self.sim_time)

    def _check_doing(self) -> None:
        d = self.doing
        if d is None or d.phase is not Phase.REACHING or d.interrupt.is_set():
            return
        b = self.tree.behaviors[d.choice.node]
        if b.done:
            self._interrupt(f"{d.choice.object} was placed by {b.done_by}")
        elif self.state is not None:
            now = np.asarray(self.state.objects[d.choice.object].position)
            if float(np.linalg.norm(now - d.start_pose)) > DISPLACED:
                self._interrupt(f"{d.choice.object} moved away")

    def _hesitate(self, d: Doing | None) -> None:
        """Asked about the object being reached for, a person stops the hand where it is until they have answered."""
        if d is None or d.phase is not Phase.REACHING or d.hesitating or self.state is None:
            return
        d.hesitating = True
        self.send("hold")

    async def _until(self, *events: asyncio.Event) -> None:
        """Wait until any of ``events`` is set."""
        waits = [asyncio.ensure_future(e.wait()) for e in events]
        try:
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waits:
                w.cancel()

    def _interrupt(self, why: str, conceded: bool = False) -> None:
        d = self.doing
        if d is None:
            return
        d.why, d.conceded = why, conceded
        d.interrupt.set()

    # ------------------------------------------------------------------ the hand
    def _on_hand(self, msg: HandResult, _key: str) -> None:
        fut = self.pending.pop(msg.request_id, None)
        if fut is not None and not fut.done():
            fut.set_result(msg)

    def send(
        self, action: str, path: np.ndarray | None = None, duration: float = 0.0, obj: str | None = None,
    ) -> asyncio.Future[HandResult]:
        """Publish one HandCommand; the future resolves with the world's HandResult."""
        self.n_commands += 1
        rid = f"{self.name}-{self.n_commands}"
        fut: asyncio.Future[HandResult] = asyncio.get_running_loop().create_future()
        self.pending[rid] = fut
        cmd = HandCommand(
            request_id=rid, human=self.name, action=action,
            path=[tuple(map(float, q)) for q in path] if path is not None else [], duration=duration, object=obj,
        )
        self.bus.publish(self.keys.world_hand(self.name), cmd)
        return fut

    async def command(
        self, action: str, path: np.ndarray | None = None, duration: float = 0.0, obj: str | None = None,
        interrupt: asyncio.Event | None = None,
    ) -> HandResult | None:
        """Send a command and wait for its result (None if ``interrupt`` fires first); the world gone -> GaveUp."""
        fut = self.send(action, path, duration, obj)
        waits: set[asyncio.Future] = {fut}
        stop = asyncio.ensure_future(interrupt.wait()) if interrupt is not None else None
        if stop is not None:
            waits.add(stop)
        try:
            done, _ = await asyncio.wait(
                waits, timeout=COMMAND_MARGIN_WALL_S + duration, return_when=asyncio.FIRST_COMPLETED,
            )
        finally:
            if stop is not None:
                stop.cancel()
        if fut in done:
            return fut.result()
        if stop is not None and stop in done:
            return None
        raise GaveUp(f"the world did not answer hand command {action} within {COMMAND_MARGIN_WALL_S + duration:.0f} s")

    def hand(self) -> np.ndarray:
        assert self.state is not None
        return np.asarray(self.state.hands[self.name].position, float)

    def _tallest(self, exclude: str | None) -> float:
        assert self.state is not None
        top = self.scenario.world.table_top
        for name, pose in self.state.objects.items():
            if name == exclude:
                continue
            top = max(top, pose.position[2] + half_height(self.scenario.objects[name]))
        return top

    def _half(self, obj: str) -> float:
        return half_height(self.scenario.objects[obj])

    async def retract(self) -> None:
        """Bring the hand back toward its rest pose, clearing everything on the table."""
        assert self.rest is not None
        here = self.hand()
        lift = clearance_lift(here[2], self.rest[2], self._tallest(None), HAND_HALF, REACH_MIN_LIFT)
        p = self.policy
        path, dur = reach_path(here, self.rest, p.reach_speed, p.curvature, p.timing_noise, self.rng, lift=lift)
        await self.command("move", path, dur)

    # ------------------------------------------------------------------ time
    async def sim_sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of simulated time (the world's clock, whatever its speed)."""
        end = self.sim_time + seconds
        while self.sim_time < end:
            await self.wait_change(WORLD_SILENT_WALL_S)

    async def robot_on(self, obj: str, patience: float = ROBOT_ON_PATIENCE_SIM_S) -> None:
        """Wait until a robot's arm is seen setting out for ``obj`` (the world's effector state), or ``patience``
        simulated seconds: a scripted conflict that does not hang on which process booted first."""
        end = self.sim_time + patience
        while self.sim_time < end and not (
                self.state is not None and any(e.working_on == obj for e in self.state.effectors.values())):
            await self.wait_change(WORLD_SILENT_WALL_S)

    async def wait_change(self, timeout: float) -> None:
        self.changed.clear()
        try:
            await asyncio.wait_for(self.changed.wait(), timeout)
        except TimeoutError:
            pass
        if time.monotonic() - self.last_state_wall > WORLD_SILENT_WALL_S:
            raise GaveUp(f"no world state for {WORLD_SILENT_WALL_S:.0f} s")

    # ------------------------------------------------------------------ questions
    def _on_question(self, msg: Question, _key: str) -> None:
        if msg.human != self.name or msg.id in self.answered:
            return
        self.answered[msg.id] = "concede"  # placeholder until decided: a duplicate id is never answered twice
        task = asyncio.ensure_future(self._answer(msg))
        self.tasks.add(task)
        task.add_done_callback(self.tasks.discard)

    def _doing_on(self, node: str) -> Doing | None:
        """The behavior the person is on, if it is ``node``'s."""
        d = self.doing
        return d if d is not None and d.on(node) else None

    async def _answer(self, q: Question) -> None:
        async with self.question_lock:
            decision = await self._decide(q)
            self.answered[q.id] = decision
            self.bus.publish(self.keys.answer(q.robot), DialogAnswer(
                id=q.id, human=self.name, robot=q.robot, node=q.node, decision=decision, wall_time=time.time(),
            ))
            log.info("%s answers %s on %s: %s", self.name, q.robot, q.node, decision)
            self.recording.text(dialog_log(self.name), f"{self.name} answers {q.robot} ({q.id}) on {q.node}: "
                                f"{decision}", sim_s=self.sim_time)
            self._after_answer(q, decision)

    async def _decide(self, q: Question) -> Decision:
        """The answer: a behavior the person is not reaching for is the robot's, one in hand is the person's; on
        the one being reached for the hand stops while the person (or the policy, after its delay) decides."""
        d = self._doing_on(q.node)
        if d is None or d.phase is not Phase.REACHING:
            decision: Decision = "continue" if d is not None and d.holding else "concede"
            if self.console is not None and decision == "concede":
                self.console.say(f"{q.robot} asked about {q.object}; you are not doing it, so it may go ahead.")
            return decision
        self._hesitate(d)
        if self.console is not None or self.web is not None:
            decision = await self._ask(q)
            d = self._doing_on(q.node)
            if decision == "concede" and d is not None and d.holding:
                decision = "continue"
                self._tell(f"you already hold the {q.object}; telling {q.robot} you continue")
            return decision
        await self.sim_sleep(self.policy.answer_delay_s)
        d = self._doing_on(q.node)
        if d is None:
            return "concede"
        if d.holding:
            return "continue"
        return answer(self.policy, d.choice.script, self.rng)

    def _after_answer(self, q: Question, decision: Decision) -> None:
        """The hand moves on once answered; conceding the object being reached for ends that reach."""
        d = self.doing
        if d is not None and d.hesitating:
            d.hesitating = False
            d.resumed.set()
        if decision == "concede" and d is not None and d.on(q.node) and d.phase is Phase.REACHING:
            self.taken[q.node] = self.sim_time
            if self.tree.behaviors[q.node].working_by is None:
                self.tree.set_working(q.node, q.robot)
            self._interrupt(f"conceded {q.object} to {q.robot}", conceded=True)

    def _tell(self, text: str) -> None:
        """A line for the person at the terminal or the dashboard."""
        for out in (self.console, self.web):
            if out is not None:
                out.say(text)

    async def _ask(self, q: Question) -> Decision:
        if self.web is not None:
            return await self.web.ask(q)
        assert self.console is not None
        while True:
            self.console.say(f"{q.robot} also wants the {q.object}. Do you continue with it?"
                             " [y = I continue / n = take it]")
            line = await self.console.line()
            if line is None:
                self.gave_up = True
                self.console.say("stdin closed: conceding and giving up")
                return "concede"
            text = line.strip().lower()
            if text in ("y", "yes"):
                return "continue"
            if text in ("n", "no"):
                return "concede"
            self.console.say(f"please answer y or n (got {line.strip()!r})")

    # ------------------------------------------------------------------ choosing
    def _expire_taken(self) -> None:
        now = self.sim_time
        for node in [n for n, t in self.taken.items() if now - t > TAKEN_HOLD_SIM_S]:
            if self.tree.behaviors[node].working_by is None:
                del self.taken[node]

    def _open_taken(self) -> dict[str, float]:
        self._expire_taken()
        return self.taken

    async def next_choice(self) -> Choice | None:
        """Wait the reaction time, then choose (the policy, or the person at the terminal); None when complete."""
        while not self.tree.complete:
            if self.gave_up:
                raise GaveUp("the person gave up")
            self._expire_taken()
            if self.web is not None:
                return await self.web.choose(self.tree, self._open_taken, self.robots)
            if self.console is not None:
                choice = await self._prompt()
                if choice is not None:
                    return choice
                continue
            await self.sim_sleep(reaction_delay(self.policy, self.rng))
            choice = choose(self.tree, self.policy, self.taken, self.rng, self.step)
            if choice is None:
                await self.wait_change(IDLE_POLL_WALL_S * 4)
                continue
            if choice.script is not None and choice.script.after_robot:
                await self.robot_on(choice.object)
            if choice.wait_s > 0:
                await self.sim_sleep(choice.wait_s)
                again = choose(self.tree, self.policy, self.taken, self.rng, self.step)
                if again is None or again.node != choice.node:
                    continue
            if choice.step is None and not self.tree.is_eligible(choice.node):
                continue  # a robot started on it meanwhile: choose another
            return choice
        return None

    async def _prompt(self) -> Choice | None:
        assert self.console is not None
        options = [n for n in self.tree.eligible() if n not in self.taken]
        if not options:
            self.console.say("nothing you can do right now; waiting for your teammates...")
            while not self.tree.complete and not [n for n in self.tree.eligible() if n not in self.taken]:
                await self.wait_change(IDLE_POLL_WALL_S * 4)
                self._expire_taken()
            return None
        self.console.say("Which object do you place next?")
        for i, n in enumerate(options, 1):
            self.console.say(f"  {i}. {self.tree.behaviors[n].object} ({n})")
        while True:
            line = await self.console.line()
            if line is None:
                self.console.say("stdin closed: giving up")
                raise GaveUp("stdin closed")
            text = line.strip()
            if text.isdigit() and 1 <= int(text) <= len(options):
                node = options[int(text) - 1]
                if not self.tree.is_eligible(node):
                    self.console.say(f"{self.tree.behaviors[node].object} was taken meanwhile; choose again")
                    return None
                return Choice(node, self.tree.behaviors[node].object)
            self.console.say(f"please type a number from 1 to {len(options)} (got {text!r})")

    # ------------------------------------------------------------------ doing
    async def place(self, choice: Choice) -> bool:
        """Reach, grasp, carry, release, retract; True when placed. Ends early (hand back to rest) when interrupted."""
        assert self.state is not None
        d = Doing(choice, start_pose=np.asarray(self.state.objects[choice.object].position, float))
        self.doing = d
        try:
            self.truth("reaching", choice)
            await self._reach(d)
            d.phase = Phase.GRASPING
            await self._grasp(d)
            d.phase = Phase.CARRYING
            await self._take(d)
            await self._carry(d)
            await self._set_down(d)
            self._placed(d)
            d.phase = Phase.RETRACTING
            await self.sim_sleep(SETTLE_SIM_S)
            await self.retract()
            return True
        except Interrupted as exc:
            await self._withdraw(d, exc)
            return False
        finally:
            self.doing = None

    async def _reach(self, d: Doing) -> None:
        """Move the hand to just above the object; asked mid-reach, the hand waits where it is for the answer."""
        obj, p = d.choice.object, self.policy
        target = d.start_pose + np.array([0.0, 0.0, self._half(obj) + HAND_HALF + GRASP_GAP])
        while True:
            here = self.hand()
            lift = clearance_lift(here[2], target[2], self._tallest(obj), HAND_HALF, REACH_MIN_LIFT)
            path, dur = reach_path(here, target, p.reach_speed, p.curvature, p.timing_noise, self.rng, lift=lift)
            log.info("%s reaches for %s: %.2f s, %d waypoints", self.name, obj, dur, len(path))
            res = await self.command("move", path, dur, interrupt=d.interrupt)
            if res is None or d.interrupt.is_set():
                raise Interrupted(d.why, d.conceded)
            if not d.hesitating and not d.resumed.is_set():
                return
            await self._until(d.resumed, d.interrupt)
            if d.interrupt.is_set():
                raise Interrupted(d.why, d.conceded)
            d.resumed.clear()

    async def _grasp(self, d: Doing) -> None:
        """Close the hand on the object, waiting up to LET_GO_WAIT_SIM_S for a robot that just stopped to let go of it;
        an object someone else has placed meanwhile is left where it is."""
        obj = d.choice.object
        if self.state is not None:
            pose = self.state.objects[obj]
            log.info("%s at %s: tilt %.0f deg, %.1f cm from where the reach aimed", self.name, obj,
                     tilt_deg(pose.orientation),
                     100 * float(np.linalg.norm(np.subtract(pose.position, d.start_pose)[:2])))
        waited = 0.0
        while True:
            b = self.tree.behaviors[d.choice.node]
            if b.done:
                raise Interrupted(f"{obj} was placed by {b.done_by}")
            seen = self.state.objects[obj] if self.state is not None else None
            if seen is not None and at_goal(self.scenario, obj, seen.position, seen.orientation, z_tol=AT_GOAL_Z):
                raise Interrupted(f"{obj} already stands at its goal")  # a robot set it down meanwhile
            res = await self.command("grasp", obj=obj)
            if res is None or res.ok or "handled by a robot" not in res.detail or waited >= LET_GO_WAIT_SIM_S:
                break
            await self.sim_sleep(LET_GO_POLL_SIM_S)
            waited += LET_GO_POLL_SIM_S
        if res is None or not res.ok:
            raise Interrupted(f"could not grasp {obj}: {res.detail if res else 'no answer'}")

    async def _take(self, d: Doing) -> None:
        """The object in hand: the person works on it now, unless a robot finished it as the hand closed."""
        node = d.choice.node
        self.tree.set_working(node, self.name)
        self.truth("carrying", d.choice)
        await self.sim_sleep(SETTLE_SIM_S)
        b = self.tree.behaviors[node]
        if b.done and b.done_by != self.name:
            await self.command("release")
            raise Interrupted(f"{d.choice.object} was placed by {b.done_by}")

    async def _carry(self, d: Doing) -> None:
        """Carry the object over its goal, just above the table, clearing everything else on it."""
        assert self.state is not None
        obj, p = d.choice.object, self.policy
        hand = self.hand()
        offset = hand - np.asarray(self.state.objects[obj].position, float)
        spec = self.scenario.objects[obj]
        goal = np.array([spec.goal[0], spec.goal[1], self.scenario.world.table_top + self._half(obj) + PLACE_GAP])
        end = goal + offset
        below = offset[2] + self._half(obj)
        lift = clearance_lift(hand[2], end[2], self._tallest(obj), below, CARRY_MIN_LIFT)
        path, dur = carry_path(hand, end, p.reach_speed, p.curvature, p.timing_noise, self.rng, lift=lift)
        await self.command("move", path, dur)
        await self.sim_sleep(SETTLE_SIM_S)

    async def _set_down(self, d: Doing) -> None:
        """Let go of the object; one that did not end up upright at its goal (knocked on the way) is not placed."""
        obj = d.choice.object
        await self.command("release")
        await self.sim_sleep(SETTLE_SIM_S)
        if self.state is not None:
            pose = self.state.objects[obj]
            log.info("%s released %s at %s (tilt %.0f deg), %.1f cm from its goal", self.name, obj,
                     tuple(round(c, 3) for c in pose.position), tilt_deg(pose.orientation),
                     100 * goal_miss(self.scenario, obj, pose.position))
            if not at_goal(self.scenario, obj, pose.position, pose.orientation, z_tol=AT_GOAL_Z):
                raise Interrupted(f"{obj} did not end up upright at its goal")

    def _placed(self, d: Doing) -> None:
        choice = d.choice
        self.tree.set_done(choice.node, self.name)
        if choice.step is not None:
            self.step = choice.step + 1
        self.truth("placed", choice)

    async def _withdraw(self, d: Doing, exc: Interrupted) -> None:
        """Stop the behavior: say so, let go of it in the person's tree, and bring the hand back to rest.
        A scripted step is attempted once; an object left for another reason is not chosen again for a while."""
        choice = d.choice
        d.phase = Phase.WITHDRAWING
        log.info("%s stops %s: %s", self.name, choice.object, exc)
        self.truth("conceded" if exc.conceded else "idle", choice)
        if self.tree.behaviors[choice.node].working_by == self.name:
            self.tree.clear_working(choice.node, self.name)
        if choice.step is not None:
            self.step = choice.step + 1
        elif not exc.conceded:
            self.taken.setdefault(choice.node, self.sim_time)
        await self.retract()

    async def live(self) -> int:
        """The person's whole run: until the task is complete (0), or they give up (0 in interactive mode).
        A person starts once every robot of the team is seen ready (has said what it is doing), or after
        ``robots_wait`` wall seconds."""
        deadline = time.monotonic() + WORLD_WAIT_WALL_S
        while self.state is None or self.rest is None:
            if time.monotonic() > deadline:
                log.error("%s: no world state with this hand after %.0f s", self.name, WORLD_WAIT_WALL_S)
                return 1
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), 0.5)
            except TimeoutError:
                pass
        deadline = time.monotonic() + self.robots_wait
        while not self.robots <= set(self.last_status) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        self.truth("idle")
        try:
            while True:
                choice = await self.next_choice()
                if choice is None:
                    break
                if self.console is not None:
                    self.console.say(f"you reach for the {choice.object}")
                await self.place(choice)
        except GaveUp as exc:
            log.warning("%s gives up: %s", self.name, exc)
            self.truth("idle")
            if self.console is not None:
                self.console.say(f"giving up: {exc}")
                return 0
            return 1
        self.truth("done")
        self._tell("the task is complete, thank you!")
        return 0


async def run(
    scenario: Scenario, name: str, bus_config: BusConfig, team: str, seed: int = 0, interactive: bool = False,
    stdin: TextIO | None = None, stdout: TextIO | None = None, robots_wait: float = ROBOTS_WAIT_WALL_S,
    recording: Recording | None = None, web: bool = False,
) -> int:
    """Play person ``name`` of ``scenario`` on ``team`` until the task is complete, SIGTERM/SIGINT or giving up
    (starting once every robot is ready, or after ``robots_wait`` seconds).
    Exit code: 0 complete (or stopped, or an interactive person gave up), 1 the world never showed this hand or
    went silent, EXIT_WORLD_GONE the world server's liveliness went away."""
    spec = scenario.human(name)

    async def start(shell: Shell) -> int:
        shell.on_close(lambda: log.info("%s stopped", name))
        console = Console(stdin or sys.stdin, stdout or sys.stdout) if interactive else None
        if console is not None:
            shell.on_close(console.close)
        human = Human(scenario, spec, shell.bus, seed, console, recording=shell.recording)
        if web:
            human.web = WebPlayer(shell.bus, name, scenario.intent.dialog_timeout_s, lambda: human.sim_time)
            human.web.connect()
            shell.on_close(human.web.close)
        shell.on_close(lambda: _drain(human))
        human.robots_wait = robots_wait
        human.connect()
        return await human.live()

    return await Shell(bus_config, team, name, watch_world=True, recording=recording).run(start)


async def _drain(human: Human) -> None:
    """End the person's own tasks, and let the last truth and answers leave before the bus closes."""
    for t in list(human.tasks):
        t.cancel()
    await asyncio.gather(*human.tasks, return_exceptions=True)
    await asyncio.sleep(0.2)
