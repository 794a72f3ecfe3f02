"""Pacing simulated time to the grasp modules, so that robots decide on grasp scores of bounded simulated age.

A grasp module scores the frame it renders from a world state and publishes the scores stamped with that state's
simulated time. The world server does not step past ``SCORE_STALE_SIM_S`` beyond the newest scores of any engaged
module: on a machine too busy for the asked ``--speed``, simulated time slows (it never runs ahead), and the scores
a robot decides on are at most that old, at any speed and load. A robot decides only while its arm is idle (a
claimed behavior runs to its end), so a module whose robot executes a command is neither waited on nor renders
(``grasping.module``) until the arm retreats, its outcome settled; from then the world waits on it again, and the
robot decides once it has scores within the bound of the command's end (``agents.robot``). A module renders again at
the latest ``SCORE_STALE_SIM_S / 2`` after its last frame (``max_frame_period``), so the world always lets it reach
its next frame; the scores of that frame may be lost on the way, so the world's states name the modules it waits on
(``paced_by``) and a module so named sends its last scores again. A module engages when it comes on the bus and
disengages when it leaves it or publishes nothing for ``HUNG_WALL_S`` of wall time (hung or stopped: the team must
not stop with it).

Pure: times in, a limit out; the world server feeds it.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

SCORE_STALE_SIM_S = 2.0
HUNG_WALL_S = 10.0


def max_frame_period(stale_sim_s: float = SCORE_STALE_SIM_S) -> float:
    """The longest simulated time a grasp module may leave between frames for the world to wait on it."""
    return stale_sim_s / 2.0


@dataclass
class ScorePacer:
    """The newest scores' simulated time per robot's grasp module, and the simulated time the world may reach."""

    stale_sim_s: float = SCORE_STALE_SIM_S
    hung_wall_s: float = HUNG_WALL_S
    newest: dict[str, tuple[float, float]] = field(default_factory=dict)  # robot -> (scored sim time, wall time)
    busy: set[str] = field(default_factory=set)  # robots ``working``

    def scored(self, robot: str, sim_time: float, wall: float) -> None:
        """``robot``'s module published scores of the frame at ``sim_time`` (received at ``wall``)."""
        seen = self.newest.get(robot)
        self.newest[robot] = (max(sim_time, seen[0]) if seen is not None else sim_time, wall)

    def joined(self, robot: str, sim_time: float, wall: float) -> None:
        """``robot``'s module came on the bus at ``sim_time``: until its first scores, the world waits on it as if
        it had scored then (a module takes seconds to start, which is no reason for robots to decide later)."""
        if robot not in self.newest:
            self.newest[robot] = (sim_time, wall)

    def left(self, robot: str) -> None:
        """``robot``'s module left the bus: the world no longer waits for it."""
        self.newest.pop(robot, None)

    def working(self, robots: Collection[str], sim_time: float) -> None:
        """The robots whose arms execute a command, not yet retreating, at ``sim_time``: their modules are not waited
        on. One that stops working is waited on as if it had scored at ``sim_time``, so the world does not stop the
        moment an arm begins to retreat; the robot itself decides on nothing older than the bound from its
        command's end (``agents.robot``), and the module's next frame is taken at that time or later."""
        for r in self.busy - set(robots):
            if r in self.newest:
                sim, wall = self.newest[r]
                self.newest[r] = (max(sim, sim_time), wall)
        self.busy = set(robots)

    def engaged(self, wall: float) -> dict[str, float]:
        """Robot -> its newest scores' simulated time, for every module the world waits on at ``wall``: not hung,
        and its robot not ``working``."""
        return {r: sim for r, (sim, seen) in self.newest.items()
                if wall - seen <= self.hung_wall_s and r not in self.busy}

    def limit(self, wall: float) -> float | None:
        """The simulated time the world may step to at ``wall`` (None: no module to wait on)."""
        engaged = self.engaged(wall)
        return min(engaged.values()) + self.stale_sim_s if engaged else None

    def holding(self, sim_time: float, wall: float, step: float) -> list[str]:
        """The robots whose modules hold the world at ``sim_time``: it is within one physics ``step`` of what their
        scores allow (where the world stops, its steps counted in floating point, short of the bound or on it)."""
        return sorted(r for r, sim in self.engaged(wall).items() if sim + self.stale_sim_s - sim_time <= step + 1e-9)
