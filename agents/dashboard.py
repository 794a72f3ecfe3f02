"""The team's dashboard as state: what the page shows, folded from the run's messages (pure; the web side is
``agents.dashboard_web``).

Live, it takes the recorder's rows as the recorder writes them (node events, people's truth, intents, questions,
answers, teammates leaving: the rows of ``events.jsonl``), every teammate's ``PeerStatus`` (activation level and
potential per behavior), the world's states (the table's top view) and each web-played person's
``PersonPrompt``; for a finished run the same rows come from ``events.jsonl`` and the end from ``summary.json``.
``snapshot`` is what the page draws: each teammate's tree with its node states and potentials, who works on what,
the timeline (``agents.timeline.spans``, the rows of ``timeline.png``), claims lost, failures and their causes,
dialogs, and the people's prompts; ``table`` is the top view.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from agents.invariants import allocation
from agents.timeline import spans, time_range
from bus.messages import PeerStatus, PersonPrompt, WorldState
from scenarios.schema import Scenario, TaskNode

# pybullet_data's table.urdf at scale 1 spans x +-0.751, y +-0.501 m around its position (its AABB, links included);
# the world scales it by table_top / 0.625 (``world.scene``).
TABLE_HALF_AT_SCALE_1 = (0.751, 0.501)
TABLE_URDF_TOP = 0.625
MAX_LIST = 200  # the newest this many claims lost, failures and dialogs are shown
RATE_WINDOW_WALL_S = 3.0  # the world's speed for a countdown is measured over this much wall time


def _goal_state(kind: str, children: list[str]) -> str:
    """A goal node's state from its children's, as the tree derives it: done by its rule (THEN, AND: all; OR:
    one), working while a descendant is worked on, active while one is active."""
    done = [c == "done" for c in children]
    if (any(done) if kind == "OR" else all(done)):
        return "done"
    for state in ("working", "active"):
        if state in children:
            return state
    return "inactive"


def yaw_of(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Dashboard:
    """Everything the page shows, from the run's messages; ``version`` counts the changes the page has to see."""

    def __init__(self, scenario: Scenario, *, live: bool = True, speed: float | None = None,
                 web_people: tuple[str, ...] = (), clock: Callable[[], float] = time.monotonic) -> None:
        self.scenario = scenario
        self.live = live
        self.speed = speed
        self.web_people = web_people
        self.robots = [t.name for t in scenario.teammates]
        self.people = [h.name for h in scenario.humans]
        self.object_of = {b.label: b.object for b in scenario.behaviors()}
        self.rows: list[dict] = []
        self.states: dict[str, dict[str, str]] = {}  # agent -> behavior -> state, from the rows
        self.potentials: dict[str, dict[str, tuple[float, float]]] = {}  # robot -> behavior -> (level, potential)
        self.world: WorldState | None = None
        self.prompts: dict[str, PersonPrompt] = {}
        self.summary: dict | None = None
        self.ended: str | None = None
        self.version = 0
        self.world_version = 0
        self.clock = clock
        self._pace: deque[tuple[float, float]] = deque()  # (wall, simulated) of recent world states

    # ------------------------------------------------------------------ what arrives
    def on_row(self, row: dict) -> None:
        """One row of the run's record (as ``Recorder`` writes it to ``events.jsonl``)."""
        self.rows.append(row)
        if "state" in row and "node" in row:
            self.states.setdefault(row["agent"], {})[row["node"]] = row["state"]
        self.version += 1

    def on_status(self, msg: PeerStatus, _key: str = "") -> None:
        """A teammate's activation levels and potentials (its node states come from the events)."""
        if msg.agent not in self.robots:
            return
        mine = self.potentials.setdefault(msg.agent, {})
        changed = False
        for r in msg.nodes:
            now = (round(r.activation_level, 3), round(r.activation_potential, 3))
            if mine.get(r.node) != now:
                mine[r.node] = now
                changed = True
        if changed:
            self.version += 1

    def on_world(self, msg: WorldState, _key: str = "") -> None:
        if self.world is not None and msg.sim_time < self.world.sim_time:
            return
        self.world = msg
        self.world_version += 1
        now = self.clock()
        if not self._pace or now - self._pace[-1][0] >= 0.1:
            self._pace.append((now, msg.sim_time))
        while now - self._pace[0][0] > RATE_WINDOW_WALL_S:
            self._pace.popleft()

    def pace(self) -> float | None:
        """Simulated seconds per wall second lately (the asked speed until a second of world states is in)."""
        if len(self._pace) >= 2 and self._pace[-1][0] - self._pace[0][0] >= 1.0:
            (w0, s0), (w1, s1) = self._pace[0], self._pace[-1]
            if s1 > s0:
                return (s1 - s0) / (w1 - w0)
        return self.speed

    def on_prompt(self, msg: PersonPrompt, _key: str = "") -> None:
        last = self.prompts.get(msg.human)
        if msg.human not in self.web_people or (last is not None and msg.seq <= last.seq
                                                and msg.wall_time <= last.wall_time):
            return
        self.prompts[msg.human] = msg
        self.version += 1

    def on_end(self, summary: dict) -> None:
        self.summary = summary
        self.ended = summary.get("ended")
        self.version += 1

    # ------------------------------------------------------------------ what the page shows
    def agents(self) -> list[str]:
        """The teammates whose trees are shown: robots, people, then robots' models of people, as seen."""
        seen = [a for a in self.states if a not in self.robots and a not in self.people]
        return [*self.robots, *self.people, *sorted(seen)]

    def tree(self, agent: str) -> dict:
        """``agent``'s tree: every node with its state (a goal's derived from its children), a behavior's activation
        level and potential as the teammate last reported them (robots only)."""
        states = self.states.get(agent, {})
        pots = self.potentials.get(agent, {})

        def node(n: TaskNode) -> dict:
            if n.type == "PLACE":
                level, potential = pots.get(n.label, (None, None))
                return {"name": n.label, "type": n.type, "object": n.object, "state": states.get(n.label, "inactive"),
                        "level": level, "potential": potential}
            kids = [node(c) for c in n.children]
            return {"name": n.label, "type": n.type, "state": _goal_state(n.type, [k["state"] for k in kids]),
                    "children": kids}

        return node(self.scenario.task)

    def working(self) -> dict[str, str]:
        """teammate -> the behavior it works on now (people by their truth, robots by their events)."""
        return {a: n for a in [*self.robots, *self.people] for n, s in self.states.get(a, {}).items()
                if s == "working"}

    def timeline(self) -> dict:
        """The rows of ``timeline.png``: per teammate, per behavior, (start, duration, state) in simulated time."""
        events = [r for r in self.rows if "state" in r and "sim_time" in r]
        shown = time_range(events)
        if self.live and self.world is not None:
            shown = (shown[0], max(shown[1], self.world.sim_time))
        agents = [a for a in self.agents() if any(e["agent"] == a for e in events)]
        return {"from": round(shown[0], 3), "to": round(shown[1], 3),
                "agents": {a: {n: [(round(s, 3), round(d, 3), st) for s, d, st in rows]
                               for n, rows in spans(events, a, shown[1]).items()} for a in agents}}

    def claims_lost(self) -> list[dict]:
        return [self._brief(r) for r in self.rows if r.get("detail", "").startswith("claim-lost")][-MAX_LIST:]

    def failures(self) -> list[dict]:
        """Behaviors given back after a try (the world's outcome and why: refused, failed, stopped) and teammates
        that left mid-behavior."""
        return [self._brief(r) for r in self.rows
                if r.get("detail", "").startswith(("failed", "left"))][-MAX_LIST:]

    @staticmethod
    def _brief(r: dict) -> dict:
        return {"sim_time": r.get("sim_time"), "agent": r["agent"], "node": r["node"], "detail": r["detail"]}

    def dialogs(self) -> list[dict]:
        """Every question with its first answer (who answered, how, and whether it was the robot's timeout)."""
        out: dict[str, dict] = {}
        for r in self.rows:
            if r.get("kind") == "question":
                out.setdefault(r["id"], {"id": r["id"], "robot": r["agent"], "human": r["human"], "node": r["node"],
                                         "asked_t": r["t"], "decision": None, "timed_out": None})
            elif r.get("kind") == "answer" and r["id"] in out and out[r["id"]]["decision"] is None:
                out[r["id"]].update(decision=r["decision"], timed_out=r["timed_out"], latency_s=r.get("latency_s"))
        return list(out.values())[-MAX_LIST:]

    def prompt(self, human: str) -> dict | None:
        """A web-played person's prompt, with the simulated seconds the robot still waits for the answer."""
        p = self.prompts.get(human)
        if p is None:
            return None
        out = p.model_dump()
        q = p.question
        if q is not None:
            now = self.world.sim_time if self.world is not None else p.sim_time
            left = max(0.0, q.asked_sim + q.timeout_s - now)
            out["question"]["left_sim_s"] = round(left, 2)
            pace = self.pace()
            out["question"]["left_wall_s"] = round(left / pace, 2) if pace else None
        out["objects"] = {n: self.object_of.get(n, n) for n in p.choices}
        return out

    def snapshot(self) -> dict:
        total = len(self.scenario.behaviors()) - sum(len(n.children) - 1 for _, n in self.scenario.task.walk()
                                                      if n.type == "OR")
        return {
            "version": self.version,
            "scenario": self.scenario.name,
            "live": self.live,
            "ended": self.ended,
            "success": self.summary.get("success") if self.summary else None,
            "summary": self.summary,
            "speed": self.speed,
            "sim_time": round(self.world.sim_time, 3) if self.world is not None else None,
            "robots": self.robots,
            "people": self.people,
            "web_people": list(self.web_people),
            "done": len(allocation(self.rows)),
            "total": total,
            "working": self.working(),
            "trees": {a: self.tree(a) for a in self.agents()},
            "timeline": self.timeline(),
            "claims_lost": self.claims_lost(),
            "failures": self.failures(),
            "dialogs": self.dialogs(),
            "prompts": {h: self.prompt(h) for h in self.web_people},
        }

    def table(self) -> dict:
        """The top view: the table, every object where it stands (or starts, before any world state) and its goal,
        the arms' hands, the people's hands and the robots' bases."""
        sc = self.scenario
        scale = sc.world.table_top / TABLE_URDF_TOP
        tx, ty, _ = sc.world.table_position
        w = self.world
        objects = {}
        for name, spec in sc.objects.items():
            pose = w.objects.get(name) if w is not None else None
            x, y = (pose.position[0], pose.position[1]) if pose is not None else spec.start
            yaw = yaw_of(pose.orientation) if pose is not None else math.radians(spec.start_yaw)
            objects[name] = {"x": round(x, 4), "y": round(y, 4), "yaw": round(yaw, 3), "shape": spec.shape,
                             "size": spec.size[:2], "goal": spec.goal,
                             "color": [round(c, 3) for c in spec.color[:3]]}
        return {
            "sim_time": round(w.sim_time, 3) if w is not None else None,
            "table": {"x": tx, "y": ty, "half": [TABLE_HALF_AT_SCALE_1[0] * scale, TABLE_HALF_AT_SCALE_1[1] * scale]},
            "objects": objects,
            "effectors": {r: {"x": round(e.pose.position[0], 4), "y": round(e.pose.position[1], 4),
                              "z": round(e.pose.position[2], 4), "busy": e.busy, "working_on": e.working_on}
                          for r, e in (w.effectors.items() if w is not None else ())},
            "hands": {h: {"x": round(p.position[0], 4), "y": round(p.position[1], 4)}
                      for h, p in (w.hands.items() if w is not None else ())},
            "bases": {t.name: {"x": t.base[0], "y": t.base[1]} for t in sc.teammates}
            | {h.name: {"x": h.base[0], "y": h.base[1]} for h in sc.humans},
        }


def load_run(run_dir: Path, scenario: Scenario) -> Dashboard:
    """A finished run's dashboard, from its ``events.jsonl`` and ``summary.json`` (it has no bus)."""
    dash = Dashboard(scenario, live=False)
    events = run_dir / "events.jsonl"
    for line in events.read_text(encoding="utf-8").splitlines():
        if line.strip():
            dash.on_row(json.loads(line))
    summary = run_dir / "summary.json"
    if summary.exists():
        s = json.loads(summary.read_text(encoding="utf-8"))
        dash.speed = s.get("speed")
        dash.on_end(s)
    return dash
