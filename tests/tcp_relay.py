"""A delaying TCP relay: stands in for netem where the kernel has none, so links between test hosts are slow.

Listens on one address and, for every connection accepted, connects to the target; each chunk read in either
direction is held for ``delay ± jitter`` ms and then written on, never before the chunk read ahead of it, so the
byte stream arrives whole and in order, only late. Run as its own process:
``python tests/tcp_relay.py --listen 10.200.0.4:7447 --target 10.200.0.1:7447 --delay 30 --jitter 10``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import random
import signal
import sys
import time

CHUNK = 256 * 1024


def _split(address: str) -> tuple[str, int]:
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {address!r}")
    return host, int(port)


class Relay:
    """Accepts connections on ``listen`` and pipes each to ``target`` with the configured delay both ways."""

    def __init__(self, listen: tuple[str, int], target: tuple[str, int], delay_ms: float, jitter_ms: float,
                 seed: int = 0) -> None:
        self.listen = listen
        self.target = target
        self.delay_s = delay_ms / 1000.0
        self.jitter_s = jitter_ms / 1000.0
        self.rng = random.Random(seed)
        self.connections = 0
        self._tasks: set[asyncio.Task] = set()

    def hold(self) -> float:
        """How long the next chunk waits: delay plus uniform jitter, never negative."""
        return max(0.0, self.delay_s + self.rng.uniform(-self.jitter_s, self.jitter_s))

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Copy one direction; a chunk is released at its own due time or after the previous one, whichever is later."""
        queue: asyncio.Queue[tuple[float, bytes] | None] = asyncio.Queue()

        async def read() -> None:
            try:
                while data := await reader.read(CHUNK):
                    queue.put_nowait((time.monotonic() + self.hold(), data))
            except (ConnectionError, OSError):
                pass
            finally:
                queue.put_nowait(None)

        async def write() -> None:
            last = 0.0
            while (item := await queue.get()) is not None:
                due, data = item
                last = max(due, last)
                wait = last - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                writer.write(data)
                await writer.drain()
            if writer.can_write_eof():
                writer.write_eof()

        reading = asyncio.create_task(read())
        try:
            await write()
        finally:
            reading.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reading

    async def _serve(self, client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        self.connections += 1
        peer = client_w.get_extra_info("peername")
        print(f"relay: connection {self.connections} from {peer[0]}:{peer[1]}", flush=True)
        target_w: asyncio.StreamWriter | None = None
        try:
            target_r, target_w = await asyncio.open_connection(*self.target)
            ways = [asyncio.create_task(self._pump(client_r, target_w)),
                    asyncio.create_task(self._pump(target_r, client_w))]
            try:
                await asyncio.gather(*ways)
            except (ConnectionError, OSError):
                pass
            finally:
                for way in ways:
                    way.cancel()
                await asyncio.gather(*ways, return_exceptions=True)
        except asyncio.CancelledError:
            pass  # the relay is shutting down; ending quietly keeps asyncio's stream callback from logging it
        except (ConnectionError, OSError) as exc:
            print(f"relay: cannot reach {self.target[0]}:{self.target[1]}: {exc}", file=sys.stderr, flush=True)
        finally:
            for w in (client_w, target_w):
                if w is not None:
                    w.close()
                    with contextlib.suppress(Exception):
                        await w.wait_closed()
            self._tasks.discard(task)

    async def run(self, ready: asyncio.Event | None = None) -> None:
        """Serve until cancelled; every open connection is closed on the way out."""
        server = await asyncio.start_server(self._serve, *self.listen)
        print(f"relay listening on {self.listen[0]}:{self.listen[1]} -> {self.target[0]}:{self.target[1]} "
              f"({self.delay_s * 1000:.0f} ± {self.jitter_s * 1000:.0f} ms each way)", flush=True)
        if ready is not None:
            ready.set()
        try:
            async with server:
                await server.serve_forever()
        finally:
            for t in list(self._tasks):
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)


async def _main(args: argparse.Namespace) -> int:
    relay = Relay(args.listen, args.target, args.delay, args.jitter, args.seed)
    task = asyncio.current_task()
    assert task is not None
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    try:
        await relay.run()
    except asyncio.CancelledError:
        pass
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", type=_split, required=True, help="HOST:PORT to accept connections on")
    p.add_argument("--target", type=_split, required=True, help="HOST:PORT every connection is relayed to")
    p.add_argument("--delay", type=float, default=30.0, help="ms each chunk is held, each way")
    p.add_argument("--jitter", type=float, default=0.0, help="uniform ± ms around --delay")
    p.add_argument("--seed", type=int, default=0)
    return asyncio.run(_main(p.parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())
