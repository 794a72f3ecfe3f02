"""One Zenoh session per process, bridged into asyncio.

zenoh-python 1.x calls back on its own threads; every delivery is handed to the owning event loop with
``call_soon_threadsafe`` so that teammates are plain single-threaded asyncio code. Payloads are validated
against their pydantic schema (or a binary decoder) on arrival: a malformed or unexpected message is logged
and dropped.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from bus.config import BusConfig
from bus.faults import FaultInjector, FaultPlan
from bus.keys import Keys

M = TypeVar("M", bound=BaseModel)
T = TypeVar("T")
log = logging.getLogger("hrteam.bus")

MAX_PAYLOAD = 4 * 1024 * 1024


class BusUnreachable(Exception):
    """The session could not open: no router or peer answered at the endpoints within the wait."""

    def __init__(self, config: BusConfig, cause: zenoh.ZError) -> None:
        where = ", ".join(config.connect) or ", ".join(config.listen) or "a free loopback port"
        reason = str(cause).split("!", 1)[0].split(" at /", 1)[0].strip()
        super().__init__(f"cannot join the bus at {where} ({reason})")


class Bus:
    """A process's bus connection: typed publish and subscribe, liveliness, always closed on exit."""

    def __init__(
        self,
        config: BusConfig,
        team: str,
        loop: asyncio.AbstractEventLoop | None = None,
        faults: FaultPlan | None = None,
    ) -> None:
        self.config = config
        self.faults = FaultInjector(faults or config.faults)
        self.keys = Keys(team)
        self.loop = loop
        self._session: zenoh.Session | None = None
        self._undeclare: list = []
        self.dropped = 0

    # lifecycle -------------------------------------------------------------
    def open(self) -> Bus:
        if self.loop is None:
            self.loop = asyncio.get_running_loop()
        try:
            self._session = zenoh.open(self.config.to_zenoh())
        except zenoh.ZError as exc:
            raise BusUnreachable(self.config, exc) from None
        return self

    def close(self) -> None:
        session, self._session = self._session, None
        if session is None:
            return
        if self.faults.plan.active:
            c = self.faults.counts
            log.info("faults injected: sent %d lost %d duplicated %d delayed %d reordered %d",
                     c.sent, c.lost, c.duplicated, c.delayed, c.reordered)
        for entity in reversed(self._undeclare):
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - closing must never raise
                pass
        self._undeclare.clear()
        try:
            session.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> Bus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("bus is not open")
        return self._session

    # delivery --------------------------------------------------------------
    def _deliver(self, fn: Callable, *args: object) -> None:
        loop = self.loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:
            pass  # loop shutting down

    def _decode(self, decode: Callable[[bytes], T], what: str, key: str, payload: bytes) -> T | None:
        if len(payload) > MAX_PAYLOAD:
            self.dropped += 1
            log.warning("dropped oversized message on %s (%d bytes)", key, len(payload))
            return None
        try:
            return decode(payload)
        except (ValidationError, ValueError) as exc:
            self.dropped += 1
            first = exc.errors()[0] if isinstance(exc, ValidationError) else {"msg": str(exc), "loc": ()}
            log.warning("dropped malformed %s on %s: %s at %s", what, key, first["msg"], first["loc"])
            return None

    # publish / subscribe ---------------------------------------------------
    def publish(self, key: str, msg: BaseModel, *, reliable: bool = True) -> None:
        """Put one message (through the fault plan); protocol messages block rather than drop under congestion."""
        self.put(key, msg.model_dump_json().encode(), reliable=reliable)

    def put(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        """Put raw bytes through the fault plan (also used to inject garbage in tests)."""
        for delay in self.faults.deliveries(key):
            if delay <= 0:
                self._put_now(key, payload, reliable)
            elif self.loop is not None:
                self.loop.call_later(delay, self._put_now, key, payload, reliable)

    def _put_now(self, key: str, payload: bytes, reliable: bool) -> None:
        if self._session is None:
            return
        cc = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        self._session.put(key, payload, congestion_control=cc, express=reliable)

    def publish_bytes(self, key: str, payload: bytes, reliable: bool = False) -> None:
        """Put a binary message (e.g. a camera frame) through the fault plan; best-effort unless ``reliable``."""
        self.put(key, payload, reliable=reliable)

    def subscribe(self, key_expr: str, model: type[M], callback: Callable[[M, str], None]) -> None:
        """Call ``callback(message, key)`` on the event loop for every valid message under ``key_expr``."""
        self._subscribe(key_expr, model.model_validate_json, model.__name__, callback)

    def subscribe_raw(self, key_expr: str, decode: Callable[[bytes], T], callback: Callable[[T, str], None]) -> None:
        """Call ``callback(decode(payload), key)`` on the event loop; payloads whose decode raises ValueError are
        dropped."""
        self._subscribe(key_expr, decode, getattr(decode, "__name__", "payload"), callback)

    def _subscribe(
        self, key_expr: str, decode: Callable[[bytes], T], what: str, callback: Callable[[T, str], None]
    ) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            msg = self._decode(decode, what, key, sample.payload.to_bytes())
            if msg is not None:
                self._deliver(self._safe, callback, msg, key)

        self._undeclare.append(self.session.declare_subscriber(key_expr, on_sample))

    def _safe(self, callback: Callable, *args: object) -> None:
        try:
            callback(*args)
        except Exception:  # noqa: BLE001 - one bad message must never take a teammate down
            self.dropped += 1
            log.exception("handler failed; message dropped")

    # liveliness ------------------------------------------------------------
    def declare_alive(self, agent: str) -> None:
        """Announce this process as ``agent`` for as long as the session lives."""
        self._undeclare.append(self.session.liveliness().declare_token(self.keys.alive(agent)))

    def watch_alive(self, callback: Callable[[str, bool], None]) -> None:
        """Call ``callback(agent, alive)`` for every teammate's token appearing or going away (history included)."""

        def on_sample(sample: zenoh.Sample) -> None:
            agent = self.keys.agent_of_alive(str(sample.key_expr))
            self._deliver(self._safe, callback, agent, sample.kind == zenoh.SampleKind.PUT)

        self._undeclare.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all(), on_sample, history=True)
        )

    def alive_now(self, timeout: float = 1.0) -> set[str] | None:
        """The teammates whose liveliness tokens exist right now, by query (blocking up to ``timeout``); None if
        the query got no answer at all, which says nothing about who is alive."""
        try:
            replies = list(self.session.liveliness().get(self.keys.alive_all(), timeout=timeout))
        except Exception:  # noqa: BLE001 - a failed lookup (a closing session, a timeout) tells nothing
            return None
        agents = {self.keys.agent_of_alive(str(r.ok.key_expr)) for r in replies if r.ok is not None}
        return agents or None

    def peers_connected(self) -> int:
        """How many Zenoh peers or routers this session reaches right now."""
        info = self.session.info
        return len(list(info.peers_zid())) + len(list(info.routers_zid()))
