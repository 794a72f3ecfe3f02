"""The dashboard's web side: a Starlette app that serves the page (``agents/static/dashboard.html``), pushes the
``Dashboard``'s state to it by Server-Sent Events, and turns a web-played person's clicks into ``PersonInput``
messages on the bus; uvicorn serves it inside the caller's event loop (the launcher's, beside its bus session and
recorder, or ``hrteam dashboard``'s for a finished run, which has no bus and takes no clicks).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import uvicorn
from pydantic import ValidationError
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Route

from agents.dashboard import Dashboard, load_run
from agents.recorder import Recorder
from bus.messages import PeerStatus, PersonInput, PersonPrompt, WorldState
from bus.session import Bus
from scenarios.schema import Scenario

log = logging.getLogger("hrteam.dashboard")

PUSH_WALL_S = 0.1  # the page sees a change within this; the top view is sent at most this often
KEEPALIVE_WALL_S = 10.0
MAX_BODY = 4096


def page() -> str:
    return resources.files("agents").joinpath("static/dashboard.html").read_text(encoding="utf-8")


@dataclass
class Web:
    """The app and what it serves: the dashboard, and where a click goes (None: a finished run, no clicks)."""

    dash: Dashboard
    send: Callable[[PersonInput], None] | None = None
    stopping: asyncio.Event = field(default_factory=asyncio.Event)

    def app(self) -> Starlette:
        return Starlette(routes=[
            Route("/", self.index),
            Route("/api/state", self.state),
            Route("/api/table", self.table),
            Route("/events", self.events),
            Route("/api/person/{human}", self.click, methods=["POST"]),
        ])

    async def index(self, _request: Request) -> Response:
        return HTMLResponse(page())

    async def state(self, _request: Request) -> Response:
        return JSONResponse(self.dash.snapshot())

    async def table(self, _request: Request) -> Response:
        return JSONResponse(self.dash.table())

    async def events(self, request: Request) -> Response:
        """The page's feed: a ``state`` event whenever the dashboard changed, a ``table`` event for each newer world
        state (at most every PUSH_WALL_S), a comment now and then to keep the connection open."""

        async def feed() -> AsyncIterator[str]:
            seen = seen_table = -1
            beat = time.monotonic()
            while not self.stopping.is_set() and not await request.is_disconnected():
                if self.dash.world_version != seen_table or seen_table < 0:
                    seen_table = self.dash.world_version
                    yield f"event: table\ndata: {json.dumps(self.dash.table())}\n\n"
                if self.dash.version != seen:
                    seen = self.dash.version
                    yield f"event: state\ndata: {json.dumps(self.dash.snapshot())}\n\n"
                    beat = time.monotonic()
                elif time.monotonic() - beat > KEEPALIVE_WALL_S:
                    yield ": keepalive\n\n"
                    beat = time.monotonic()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.stopping.wait(), PUSH_WALL_S)
            yield f"event: state\ndata: {json.dumps(self.dash.snapshot() | {'server_stopped': True})}\n\n"

        return StreamingResponse(feed(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

    async def click(self, request: Request) -> Response:
        """A web-played person's click: ``{"node": ...}`` (a choice) or ``{"question": ..., "decision": ...}``."""
        human = request.path_params["human"]
        if self.send is None:
            return JSONResponse({"error": "a finished run takes no clicks"}, status_code=409)
        if human not in self.dash.web_people:
            return JSONResponse({"error": f"{human!r} is not played from the dashboard"}, status_code=404)
        body = await request.body()
        try:
            doc = json.loads(body) if len(body) <= MAX_BODY else None
            if not isinstance(doc, dict):
                raise ValueError("expected a JSON object")
            msg = PersonInput(human=human, wall_time=time.time(), **{k: doc.get(k) for k in
                                                                     ("node", "question", "decision")})
        except (ValueError, ValidationError, TypeError) as exc:
            return JSONResponse({"error": str(exc).splitlines()[0]}, status_code=422)
        self.send(msg)
        log.info("dashboard: %s clicked %s", human, msg.model_dump(exclude_none=True))
        return JSONResponse({"ok": True})


class _Server(uvicorn.Server):
    """uvicorn in someone else's event loop: the caller keeps its own Ctrl-C and SIGTERM handling."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


@dataclass
class Served:
    """A running dashboard: its address, and ``stop`` to end it (open pages get the last state first)."""

    web: Web
    server: _Server
    task: asyncio.Task
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    async def stop(self) -> None:
        self.web.stopping.set()
        await asyncio.sleep(PUSH_WALL_S * 2)  # the feeds send their last state
        self.server.should_exit = True
        with contextlib.suppress(asyncio.CancelledError, SystemExit):
            await asyncio.wait_for(self.task, 5)


async def serve(web: Web, host: str = "127.0.0.1", port: int = 0) -> Served:
    """Serve ``web`` on ``host:port`` (0: a free port) as a task of the running loop; OSError if it cannot listen."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.listen(64)
    sock.setblocking(False)
    config = uvicorn.Config(web.app(), log_level="warning", lifespan="off", timeout_graceful_shutdown=1,
                            access_log=False)
    server = _Server(config)
    task = asyncio.ensure_future(server.serve(sockets=[sock]))
    while not server.started:
        if task.done():
            task.result()
            raise OSError(f"the dashboard did not start on {host}:{port}")
        await asyncio.sleep(0.02)
    return Served(web, server, task, host, sock.getsockname()[1])


async def live(bus: Bus, scenario: Scenario, recorder: Recorder, *, speed: float, web_people: tuple[str, ...],
               host: str = "127.0.0.1", port: int = 0) -> Served:
    """A run's dashboard, following the bus in this process: the recorder's rows as it writes them, the teammates'
    statuses (potentials), the world's states and the web-played people's prompts; clicks go out on the bus."""
    dash = Dashboard(scenario, live=True, speed=speed, web_people=web_people)
    for row in recorder.events:
        dash.on_row(row)
    recorder.listeners.append(dash.on_row)
    k = bus.keys
    bus.subscribe(k.statuses(), PeerStatus, dash.on_status)
    bus.subscribe(k.world_state(), WorldState, dash.on_world)
    bus.subscribe(k.person_prompts(), PersonPrompt, dash.on_prompt)
    return await serve(Web(dash, lambda msg: bus.publish(k.person_input(msg.human), msg)), host, port)


async def finished(run_dir: Path, scenario: Scenario, host: str = "127.0.0.1", port: int = 0) -> Served:
    """A finished run's dashboard, from its files."""
    return await serve(Web(load_run(run_dir, scenario)), host, port)
