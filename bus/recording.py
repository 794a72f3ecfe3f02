"""One process's part of the run's rerun recording: every process of a run logs into the same recording (its id is
the run's id) by streaming to the run's recorder (``rerun --save``, started by the launcher, or on another host
for a distributed run), on two timelines: ``sim`` (simulated seconds) and ``wall`` (the wall clock).

Logging never blocks the process: rerun batches on its own threads and its gRPC sink drops, not waits, when the
recorder is slow or gone. It logs through rerun's native layer (``rerun_bindings``) with the archetypes of
``bus.archetypes`` (and the layout of ``bus.blueprint``), never importing the ``rerun`` package (0.35-0.5 s of
CPU a process). A process with no recorder address gets ``Recording.off()``, whose calls do nothing and which
imports neither. The entity paths every process uses are defined here, once, so the viewer's layout and the tests
that read a recording back agree with the loggers.
"""

from __future__ import annotations

import atexit
import logging
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from bus.archetypes import Components
    from bus.blueprint import Layout

log = logging.getLogger("hrteam.recording")

APPLICATION = "hrteam"
SIM, WALL = "sim", "wall"  # the two timelines
FLUSH_WALL_S = 3.0  # how long closing waits for the recorder to take what is queued
# Poses and series held back by ``later`` go out at least this often (wall s), one columnar send an entity: each send
# costs the process about as much as a row logged alone (0.4-0.6 ms, rerun's Python side and its threads). 50 entities
# sampled at 10 Hz cost 3.8 / 2.7 / 1.8 % of a core sent every 1 / 2 / 3 s; a live viewer sees them this late.
BATCH_WALL_S = 2.0


WORLD_TABLE = "world/table"


def world_object(name: str) -> str:
    return f"world/objects/{name}"


def world_base(robot: str) -> str:
    return f"world/robots/{robot}/base"


def world_link(robot: str, link: str) -> str:
    return f"world/robots/{robot}/links/{link}"


def joint_state(robot: str, joint: str) -> str:
    return f"joints/{robot}/{joint}"


def world_hand(person: str) -> str:
    return f"world/people/{person}/hand"


def camera_image(robot: str, kind: str) -> str:
    """``kind``: colour, depth or segmentation."""
    return f"cameras/{robot}/{kind}"


def crop_cloud(robot: str, obj: str) -> str:
    return f"world/grasp/{robot}/{obj}/crop"


def grasp_candidates(robot: str, obj: str) -> str:
    return f"world/grasp/{robot}/{obj}/candidates"


def published_grasp(robot: str, obj: str) -> str:
    return f"world/grasp/{robot}/{obj}/published"


def grasp_score(robot: str, obj: str, which: str) -> str:
    """``which``: filtered or raw."""
    return f"scores/{robot}/{obj}/{which}"


def grasp_log(robot: str) -> str:
    return f"logs/grasp/{robot}"


def activation(robot: str, behavior: str, which: str) -> str:
    """``which``: potential or level."""
    return f"activation/{robot}/{which}/{behavior}"


def tree_graph(teammate: str) -> str:
    return f"trees/{teammate}"


def claims_log(robot: str) -> str:
    return f"logs/claims/{robot}"


def commands_log(robot: str) -> str:
    return f"logs/commands/{robot}"


def intent_estimate(robot: str, person: str) -> str:
    return f"logs/intent/{robot}/{person}"


def true_intent(person: str) -> str:
    return f"logs/people/{person}/intent"


def dialog_log(person: str) -> str:
    return f"logs/people/{person}/dialog"


# The mesh files the viewer loads (an ``Asset3D``), by the media type it is told; pybullet also reads .dae.
MESH_MEDIA_TYPES = {".obj": "model/obj", ".stl": "model/stl", ".glb": "model/gltf-binary", ".gltf": "model/gltf+json"}

EVENTS = "logs/events"
SUMMARY = "summary"


_SHUTDOWN_AT_EXIT: list[Any] = []  # rerun's shutdown, once registered


class Recording:
    """A process's logging into the run's recording, or nothing when ``off``; ``urls`` are recorders' or viewers'
    addresses (``rerun+http://...``) or a file to write (a process's own part, e.g. in a test). ``log`` stamps each
    entry with the simulated time given (or the newest given so far) and the wall clock; it is safe from any
    thread."""

    def __init__(self, run_id: str | None, urls: Sequence[str], process: str) -> None:
        self.process = process
        self.on = bool(run_id) and bool(urls)
        self.sim_s = 0.0
        self._lock = threading.Lock()
        self._stream: Any = None
        self._held: dict[str, tuple[str, list[float], list[float], list[tuple[float, ...]]]] = {}
        self._held_since = time.monotonic()
        if not self.on:
            return
        import rerun_bindings as bindings

        from bus import archetypes

        self.archetypes = archetypes  # what the loggers build their entries with
        self._bindings = bindings
        self._stream = bindings.new_recording(application_id=APPLICATION, recording_id=run_id, make_default=False,
                                              make_thread_default=False, send_properties=False)
        sinks = [bindings.GrpcSink(url) if url.startswith("rerun") else bindings.FileSink(url)
                 for url in dict.fromkeys(urls)]
        bindings.set_sinks(sinks, recording=self._stream)
        if not _SHUTDOWN_AT_EXIT:  # as the rerun package does: what is still queued goes out at exit
            _SHUTDOWN_AT_EXIT.append(atexit.register(bindings.shutdown))
        log.info("recording %s into %s", run_id, ", ".join(urls))

    @classmethod
    def off(cls, process: str = "") -> Recording:
        return cls(None, (), process)

    def log(self, path: str, *entries: Components, sim_s: float | None = None, static: bool = False) -> None:
        """Log archetypes (``bus.archetypes``) at ``path`` at simulated time ``sim_s`` (default: the newest seen)."""
        if not self.on:
            return
        bindings = self._bindings
        components: Components = {}
        for entry in entries:
            components.update(entry)
        with self._lock:
            if sim_s is not None:
                self.sim_s = max(self.sim_s, sim_s)
            try:
                if not static:
                    at = self.sim_s if sim_s is None else sim_s
                    bindings.set_time_duration_nanos(SIM, round(at * 1e9), recording=self._stream)
                    bindings.set_time_timestamp_nanos_since_epoch(WALL, time.time_ns(), recording=self._stream)
                bindings.log_arrow_msg(path, components=components, static_=static, recording=self._stream)
            except Exception as exc:  # a bad entry must not end a teammate: it is the recording's loss only
                log.warning("not recorded at %s: %s", path, exc)

    def text(self, path: str, line: str, *, level: str = "INFO", sim_s: float | None = None) -> None:
        if self.on:
            self.log(path, self.archetypes.TextLog(line, level=level), sim_s=sim_s)

    def scalar(self, path: str, value: float, *, sim_s: float | None = None) -> None:
        if self.on:
            self.log(path, self.archetypes.Scalars(value), sim_s=sim_s)

    def later(self, path: str, kind: str, values: tuple[float, ...], sim_s: float) -> None:
        """Hold a ``kind`` row ("transform": x, y, z, qx, qy, qz, qw; "scalar": one value) of ``path`` at
        ``sim_s``, to go out with the others in one columnar send (``send_held``, at least every ``BATCH_WALL_S``).
        For what is sampled many times a second (the world's poses and joints): a live viewer sees it up to
        ``BATCH_WALL_S`` late."""
        if not self.on:
            return
        with self._lock:
            self.sim_s = max(self.sim_s, sim_s)
            _, sims, walls, rows = self._held.setdefault(path, (kind, [], [], []))
            sims.append(sim_s)
            walls.append(time.time())
            rows.append(values)
        if time.monotonic() - self._held_since >= BATCH_WALL_S:
            self.send_held()

    def send_held(self) -> None:
        """Send every row ``later`` holds, one columnar send an entity."""
        if not self.on:
            return
        with self._lock:
            held, self._held, self._held_since = self._held, {}, time.monotonic()
            for path, (kind, sims, walls, rows) in held.items():
                values = np.asarray(rows, dtype=float)
                if kind == "transform":
                    columns = self.archetypes.transform_columns(values[:, :3], values[:, 3:])
                else:
                    columns = self.archetypes.scalar_columns(values[:, 0])
                try:
                    times = self.archetypes.time_columns(sims, walls, SIM, WALL)
                    self._bindings.send_arrow_chunk(path, timelines=times, components=columns, recording=self._stream)
                except Exception as exc:  # the recording's loss only
                    log.warning("not recorded at %s: %s", path, exc)

    def blueprint(self, layout: Layout) -> None:
        """The viewer's default layout for this recording (the launcher's to send)."""
        if self.on:
            from bus.blueprint import send

            send(layout, APPLICATION, self._stream)

    def close(self) -> None:
        """Hand what is queued to the recorder (waiting at most ``FLUSH_WALL_S``), then disconnect."""
        if not self.on:
            return
        self.send_held()
        self.on = False
        try:
            self._bindings.flush(timeout_sec=FLUSH_WALL_S, recording=self._stream)
            self._bindings.disconnect(recording=self._stream)
        except Exception as exc:
            log.warning("recording not flushed: %s", exc)


def world_log() -> str:
    """The world's replies to pick-and-place commands, one text line each."""
    return "logs/world"
