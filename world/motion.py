"""Pick-and-place as real arm motion: one generator per command that yields once per simulation step.

The caller owns ``p.stepSimulation``, so several arms' generators can be interleaved in one simulation.
Poses follow the grasp-frame convention of ``world.geometry`` (z = approach, y = closing axis; each model's
frame from ``world.arms``). Joints move no faster than ``JOINT_SPEED_SHARE`` of their description's speed, so
a pick-and-place takes as long as that arm makes it. The outcome is read back from the physics: nothing is ever
teleported.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from bus.messages import Pose
from bus.vocabulary import Outcome
from scenarios.goals import at_goal, upright
from world.geometry import closing_axis, half_height, quat_to_matrix, stand_up, tilt_deg, width_along
from world.ik import IKSolver
from world.plan import MotionAbort, Site, offset, plan_pick_place, plan_place, pose
from world.scene import ARM_GAIN, TIMESTEP, Robot, Scene, hold_fingers, wake

CM_STEPS = 4
# Share of each joint's rated speed a move uses (0.03 rad a waypoint of CM_STEPS on the panda's 2.175 rad/s joints,
# the pace its motions were tuned at).
JOINT_SPEED_SHARE = 0.8276
RETREAT = 0.12
# Stopping: hold the arm this many steps; a held object lifted more than PUT_BACK_MIN (m) goes back where it was
# picked, PUT_BACK_GAP above it.
STOP_HOLD_STEPS = 20
PUT_BACK_GAP = 0.003
PUT_BACK_MIN = 0.008
LIFT_CHECK = 0.04
MOVED_BEFORE_CLOSE = 0.02  # m the object may have slid, from where the grasp was planned, when the fingers close
WELD_FORCE = 200.0
RELEASE_STEPS = 40
RELEASE_SLACK = 0.012  # m the jaws open beyond the object's width to let go of one they stood up

Q = tuple[float, float, float, float]
V3 = tuple[float, float, float]


@dataclass
class MotionResult:
    """What the physics showed at the end of one pick-and-place."""

    outcome: Outcome
    detail: str
    steps: int
    object_pose: Pose | None = None


class Arm:
    """One arm of a scene under joint position control: the low-level moves every motion is made of."""

    def __init__(self, scene: Scene, ik: IKSolver, robot: str) -> None:
        self.scene = scene
        self.cid = scene.client
        self.ik = ik
        self.robot: Robot = scene.robots[robot]
        self.name = robot
        self.steps = 0
        self.q = self._joints()
        model = self.robot.model
        self._forces = list(model.max_force)
        self._gains = [ARM_GAIN] * len(model.arm_joints)
        self._per_step = JOINT_SPEED_SHARE * np.asarray(model.max_speed) * TIMESTEP  # rad a joint may move a step

    def home(self) -> Generator[None, None, None]:
        """From wherever the arm is to its home pose, one ``yield`` per simulation step."""
        yield from self._joint_move(np.asarray(self.robot.home))

    def _joints(self) -> np.ndarray:
        states = p.getJointStates(self.robot.body, list(self.robot.arm_joints), physicsClientId=self.cid)
        return np.array([s[0] for s in states])

    def _command(self, q: ArrayLike) -> None:
        p.setJointMotorControlArray(
            self.robot.body, list(self.robot.arm_joints), p.POSITION_CONTROL,
            targetPositions=np.asarray(q, dtype=float).tolist(),
            forces=self._forces, positionGains=self._gains, physicsClientId=self.cid,
        )

    def _fingers(self, opening: float) -> None:
        """Drive the jaws towards ``opening`` m apart (0 closes them)."""
        hold_fingers(self.cid, self.robot, opening)

    def _wait(self, n: int) -> Generator[None, None, None]:
        for _ in range(n):
            self.steps += 1
            yield

    def _follow(
        self, qs: Sequence[np.ndarray], steps_each: int = CM_STEPS, settle: int = 80,
    ) -> Generator[None, None, None]:
        """Through waypoints ``qs``, each held ``steps_each`` steps or as long as the joints' speeds need."""
        last = self._joints()
        for q in qs:
            self._command(q)
            need = int(math.ceil(float(np.max(np.abs(np.asarray(q) - last) / self._per_step))))
            yield from self._wait(max(steps_each, need))
            last = np.asarray(q)
        target = qs[-1]
        for _ in range(settle // 10):
            if float(np.max(np.abs(self._joints() - target))) < 2e-3:
                break
            yield from self._wait(10)
        self.q = target

    def _joint_move(self, target: np.ndarray) -> Generator[None, None, None]:
        start = self._joints()
        n = max(2, int(math.ceil(float(np.max(np.abs(target - start) / (self._per_step * CM_STEPS))))))
        yield from self._follow([start + (target - start) * (i / n) for i in range(1, n + 1)])

    def _hand_pose(self) -> tuple[np.ndarray, Q]:
        pos, orn = self.robot.grasp_frame(self.cid)
        return np.asarray(pos, dtype=float), (orn[0], orn[1], orn[2], orn[3])


class ArmMotion(Arm):
    """Drives one arm of a scene through a pick-and-place; ``run()`` is the per-step generator.

    With ``park`` the arm ends a pick-and-place risen above where it let go instead of at home, so that its
    robot chooses its next object from there, as the paper's arms did (``WorldSpec.park_s``); ``parked`` then
    says it did. A stop always ends at home, out of a person's way."""

    def __init__(
        self, scene: Scene, ik: IKSolver, robot: str, obj: str, grasp: Pose, goal: Sequence[float], park: bool = False,
    ) -> None:
        super().__init__(scene, ik, robot)
        self.obj_name = obj
        self.obj = scene.objects[obj]
        self.spec = scene.object_spec(obj)
        self.grasp = grasp
        self.goal = (float(goal[0]), float(goal[1]))
        self.park = park
        self.parked = False
        self.leaving = False  # on the way home from where it parked, before this pick-and-place proper
        self.set_out = False  # has planned and started towards the object (``world.server`` may hold it before)
        self.weld: int | None = None
        self.stopping = False
        self.retreating = False  # the outcome is settled and the arm backs away: its robot decides again soon
        self.picked_at: Pose | None = None
        self.driven = 0.0  # m a mobile base drove to its station for this pick-and-place
        self.stood_up = False  # the object lay on its side and was put down standing
        self.release_opening = 0.0  # how far the jaws opened to let go of it, if so

    def _object_pose(self) -> tuple[np.ndarray, Q]:
        pos, orn = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)
        return np.asarray(pos, dtype=float), tuple(orn)

    def _touching(self) -> tuple[bool, bool]:
        a, b = self.robot.model.finger_links
        return self._touches(a), self._touches(b)

    def _touches(self, links: tuple[int, ...]) -> bool:
        return any(p.getContactPoints(self.robot.body, self.obj, link, -1, physicsClientId=self.cid) for link in links)

    def _attach(self) -> None:
        hp, ho = p.getLinkState(self.robot.body, self.robot.hand_link, physicsClientId=self.cid)[0:2]
        op, oo = p.getBasePositionAndOrientation(self.obj, physicsClientId=self.cid)
        ip, io = p.invertTransform(hp, ho)
        rel_pos, rel_orn = p.multiplyTransforms(ip, io, op, oo)
        wake(self.cid, self.obj)
        self.weld = p.createConstraint(
            self.robot.body, self.robot.hand_link, self.obj, -1, p.JOINT_FIXED, [0, 0, 0], rel_pos, [0, 0, 0],
            parentFrameOrientation=rel_orn, physicsClientId=self.cid,
        )
        p.changeConstraint(self.weld, maxForce=WELD_FORCE, physicsClientId=self.cid)

    def _detach(self) -> None:
        if self.weld is not None:
            p.removeConstraint(self.weld, physicsClientId=self.cid)
            self.weld = None

    def _chord(self, grasp: Pose, closing: np.ndarray) -> float | None:
        """How wide the object is where the jaws close on it: rays along the closing axis from just inside each
        open jaw onto the object, over the pads' face; the widest chord (None if no ray pair meets it: an object
        wider than the jaws, whose rays start inside it). A mesh's full extent along the axis would count a mug's
        handle beside the grasp."""
        g = quat_to_matrix(grasp.orientation)
        hand = self.robot.model.hand
        centre, reach = np.asarray(grasp.position, dtype=float), self.robot.opening / 2.0 - 0.001
        starts, ends = [], []
        for dx in (-0.5, 0.0, 0.5):
            for dz in (-0.5, 0.0, 0.5):
                at = centre + g[:, 0] * dx * hand.finger_width + g[:, 2] * dz * hand.pad_depth
                for side in (1.0, -1.0):
                    starts.append((at + side * reach * closing).tolist())
                    ends.append(at.tolist())
        hits = p.rayTestBatch(starts, ends, physicsClientId=self.cid)
        widest = None
        for k in range(0, len(hits), 2):
            a, b = hits[k], hits[k + 1]
            if a[0] == self.obj and b[0] == self.obj:
                chord = float(np.linalg.norm(np.asarray(a[3]) - np.asarray(b[3])))
                widest = chord if widest is None else max(widest, chord)
        return widest

    def _rest_z(self) -> float:
        return self.scene.table_top + half_height(self.spec)

    # phases ----------------------------------------------------------------
    def _site(self) -> Site:
        """Where the object goes; one lying on its side is stood up as it is carried."""
        orn = self._object_pose()[1]
        if upright(self.scene.scenario, self.obj_name, orn):
            return Site(self.robot.base_position, self.goal, self._rest_z())
        return Site(self.robot.base_position, self.goal, self._rest_z(), tuple(map(tuple, stand_up(orn).tolist())))

    def _retreat(self, home: bool = True) -> Generator[None, None, None]:
        """Fingers open, straight up ``RETREAT``, then home, or parked there when not ``home``. From an object it
        stood up, the hand first backs off along its approach: it came in sideways, low beside the object, and
        rising there the opening jaws drag on it."""
        self.retreating = True
        self._fingers(self.release_opening if self.stood_up else self.robot.opening)
        yield from self._wait(60)
        pos, orn = self._hand_pose()
        here = pose(pos, orn)
        if self.stood_up:
            back = self.ik.path(self.name, here, offset(here, along=-RETREAT / 2), self._joints())
            if back is not None:
                yield from self._follow(back, settle=20)
                pos, orn = self._hand_pose()
                here = pose(pos, orn)
            self._fingers(self.robot.opening)
        rise = self.ik.path(self.name, here, offset(here, dz=RETREAT), self._joints())
        if rise is not None:
            yield from self._follow(rise, settle=20)
        if home:
            yield from self.home()
        else:
            self.parked = True

    def _done(self) -> Generator[None, None, None]:
        """The retreat that ends a pick-and-place, failed or not: parked if ``park``."""
        yield from self._retreat(home=not self.park)

    def _result(self, outcome: Outcome, detail: str) -> MotionResult:
        pos, orn = self._object_pose()
        if self.driven >= 0.005:
            detail = f"drove {self.driven:.2f} m; {detail}"
        return MotionResult(outcome, detail, self.steps, pose(pos, orn))

    def run(self, via_home: bool = False) -> Generator[None, None, MotionResult]:
        """The whole pick-and-place, one ``yield`` per simulation step; returns the observed outcome. With
        ``via_home`` the arm first goes home (from where it parked; ``leaving`` until it is there), so it sets
        out on a known clear path and plans where the objects then stand."""
        self.leaving = via_home
        return self._whole()

    def _whole(self) -> Generator[None, None, MotionResult]:
        try:
            if self.leaving:
                yield from self.home()
                self.leaving = False
                self.q = self._joints()
                yield  # at home and not yet set out: the world may hold it here (``set_out``)
            return (yield from self._run())
        finally:
            if not self.stopping:
                self._detach()

    def stop(self) -> Generator[None, None, MotionResult]:
        """Abandon the pick-and-place where it is (a person wants the object): a held object is lowered straight
        back onto the table before the fingers open (dropped from the lift it would tip), then the arm retreats up
        and goes home, out of the person's way. Replaces ``run()``, which must not be stepped again."""
        self.stopping = True
        self.leaving = False
        return self._stop()

    def _stop(self) -> Generator[None, None, MotionResult]:
        self._command(self._joints())
        yield from self._wait(STOP_HOLD_STEPS)
        detail = "stopped"
        if self.weld is not None and self.picked_at is not None:
            lifted = float(self._object_pose()[0][2]) - self._rest_z()
            if lifted > PUT_BACK_MIN:
                # back where it was picked: straight down from mid-carry could land it on another object
                pos, orn = self._hand_pose()
                here = pose(pos, orn)
                g = self.picked_at
                above = pose((g.position[0], g.position[1], pos[2]), g.orientation)
                back = self.ik.path(self.name, here, above, self._joints(), spacing=0.01)
                down = (self.ik.path(self.name, above, offset(g, dz=PUT_BACK_GAP), back[-1], spacing=0.01)
                        if back else None)
                if back is not None and down is not None:
                    yield from self._follow(back)
                    yield from self._follow(down, steps_each=CM_STEPS + 2, settle=40)
                    detail += f", put {self.obj_name} back where it was"
                else:
                    detail += f", could not put {self.obj_name} back (IK)"
            self._detach()
        yield from self._retreat()
        pos, orn = self._object_pose()
        if at_goal(self.scene.scenario, self.obj_name, pos, orn):
            # stopped while setting it down: the object stands at its goal, so the behavior is done after all
            return MotionResult("placed", detail + " at the goal, fingers open, back home", self.steps, pose(pos, orn))
        return MotionResult("stopped", detail + ", fingers open, back home", self.steps, pose(pos, orn))

    def _drive(self) -> Generator[None, None, str | None]:
        """A mobile manipulator drives to the station reaching the object and its goal (the arm at home); why
        not, if no station does."""
        from world.mobile import driving, plan_drive

        obj = self._object_pose()[0]
        path = plan_drive(self.scene, self.robot, obj[:2].tolist(), self.goal)
        if path is None:
            return f"no station around the table from which the arm reaches {self.obj_name} and its goal"
        for _ in driving(self.scene, self.robot, path):
            self.steps += 1
            yield
        self.driven = abs(path[-1] - path[0])
        self.ik.move_base(self.name, self.robot.base_position, self.robot.base_orientation)
        return None

    def _run(self) -> Generator[None, None, MotionResult]:
        self.set_out = True
        opening = self.robot.opening
        if self.robot.mobile is not None:
            why = yield from self._drive()
            if why is not None:
                return self._result("refused", why)
            self.q = self._joints()
        obj_pos0, obj_orn0 = self._object_pose()
        self.ik.place_obstacles({n: p.getBasePositionAndOrientation(b, physicsClientId=self.cid)
                                 for n, b in self.scene.objects.items()})
        site = self._site()
        lying = site.stand_up is not None
        try:
            g, planned = plan_pick_place(self.ik, self.name, self.grasp, np.asarray(self.grasp.position) - obj_pos0,
                                         site, [self.q, *self.ik.seeds(self.name)], self.obj_name)
        except MotionAbort as exc:
            return self._result("refused", str(exc))
        grasp, down, approach, q_hover = g.grasp, g.down, g.approach, g.q_hover
        closing = closing_axis(grasp.orientation)
        width = (self._chord(grasp, closing) if self.spec.shape == "mesh" else None) or width_along(
            self.spec, obj_orn0, closing)
        too_wide = width > opening - 0.002

        self._fingers(self.robot.opening)
        yield from self._joint_move(q_hover)
        if down:
            yield from self._follow(down, settle=20)
        yield from self._follow(approach, steps_each=CM_STEPS, settle=480)
        moved = float(np.linalg.norm(self._object_pose()[0][:2] - obj_pos0[:2]))
        if moved > MOVED_BEFORE_CLOSE:
            # pushed while the arm came in (by the other arm, or by this arm's own fingers): closing now would
            # close beside the object and tip it; the team retries with a grasp perceived where it stands now
            yield from self._done()
            why = f"{self.obj_name} moved {moved * 100:.0f} cm before the fingers closed"
            return self._finish(too_wide, width, opening, why)
        self._fingers(0.0)
        yield from self._wait(120)
        ta, tb = self._touching()
        if ta and tb and not too_wide:
            self._attach()
            self.picked_at = pose(*self._hand_pose())

        hand_pos, _ = self._hand_pose()
        obj_pos, _ = self._object_pose()
        held = hand_pos - obj_pos
        try:
            placing = plan_place(self.ik, self.name, grasp, held, self._site(), self._joints(), self.obj_name)
        except MotionAbort:
            placing = planned  # the carry planned before the grasp, for the hold as commanded: millimetres off
        up, carry, lower = placing.up, placing.carry, placing.lower

        yield from self._follow(up)
        obj_pos, _ = self._object_pose()
        if obj_pos[2] - obj_pos0[2] < LIFT_CHECK:
            self._detach()
            yield from self._done()
            return self._finish(too_wide, width, opening, "not grasped")

        yield from self._follow(carry)
        hand_pos, _ = self._hand_pose()
        obj_pos, _ = self._object_pose()
        if abs(float(np.linalg.norm(hand_pos - obj_pos)) - float(np.linalg.norm(held))) > 0.03:
            self._detach()
            yield from self._done()
            return self._finish(too_wide, width, opening, "dropped")

        yield from self._follow(lower, steps_each=CM_STEPS + 2)
        self.stood_up = lying
        if lying:
            # jaws open just clear of it before the hold lets go: squeezed sideways, a standing object pops out
            # and tips, and opened wide some grippers' knuckles shove it (the xArm's)
            self.release_opening = min(opening, width + RELEASE_SLACK)
            self._fingers(self.release_opening)
            yield from self._wait(RELEASE_STEPS)
        self._detach()
        yield from self._done()
        yield from self._wait(30)
        return self._finish(too_wide, width, opening, "")

    def _finish(self, too_wide: bool, width: float, opening: float, detail: str) -> MotionResult:
        pos, orn = self._object_pose()
        tilt = tilt_deg(orn)
        miss = math.hypot(pos[0] - self.goal[0], pos[1] - self.goal[1])
        tol = self.scene.scenario.world.goal_tolerance
        if too_wide:
            why = f"too wide: {width * 1000:.0f} mm along the closing axis, jaws open {opening * 1000:.0f} mm"
            return self._result("failed", f"{detail}; {why}" if detail else why)
        if detail:
            return self._result("failed", detail)
        if not upright(self.scene.scenario, self.obj_name, orn):
            return self._result("failed", f"tipped over ({tilt:.0f} deg)")
        if pos[2] < self.scene.table_top - 0.02:
            return self._result("failed", "dropped off the table")
        if miss > tol:
            return self._result("failed", f"missed the goal by {miss * 100:.1f} cm")
        return self._result("placed", f"{miss * 1000:.0f} mm from the goal")


def pick_and_place(
    scene: Scene, ik: IKSolver, robot: str, obj: str, grasp: Pose, goal: Sequence[float]
) -> Generator[None, None, MotionResult]:
    """A generator stepping ``robot`` through grasping ``obj`` at ``grasp`` and putting it down at ``goal`` (x, y)."""
    return ArmMotion(scene, ik, robot, obj, grasp, goal).run()


def run_to_end(scene: Scene, motions: Sequence[Generator[None, None, MotionResult]]) -> list[MotionResult]:
    """Step the simulation until every motion has finished (for tests and benchmarks)."""
    results: list[MotionResult | None] = [None] * len(motions)
    live = list(range(len(motions)))
    while live:
        for i in list(live):
            try:
                next(motions[i])
            except StopIteration as stop:
                results[i] = stop.value
                live.remove(i)
        p.stepSimulation(physicsClientId=scene.client)
    return [r for r in results if r is not None]  # every motion ran to its end
