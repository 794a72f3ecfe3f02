"""The rerun processes around a run: the recorder, which takes every process's stream (``rerun --save``) and
writes them as they come into ``OUT/recording.rrd``, and a viewer, live or on a recorded run: rerun's native
viewer where there is a display, else its web viewer, whose address is printed.

They are rerun's own binary (from the rerun-sdk wheel), started by their pid and ended by it; a launcher starts
them before its bus session, so the kernel can end them with it (``PR_SET_PDEATHSIG``), however it ends.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import socket
import subprocess
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from bus.config import free_port

if TYPE_CHECKING:
    from bus.blueprint import Layout

RECORDING_FILE = "recording.rrd"
PORT_WAIT_WALL_S = 10.0  # how long a rerun process may take to listen
PR_SET_PDEATHSIG = 1
SEAL_WALL_S = 120.0  # the longest rewriting a recording may take (a 3 MB one takes 0.2 s)

log = logging.getLogger("hrteam.viewer")


def rerun_binary() -> Path:
    """rerun's command-line binary as the rerun-sdk wheel installs it (``rerun_cli/rerun``), run directly: its Python
    wrapper would leave the binary running when the wrapper alone is ended."""
    import rerun_cli

    return Path(rerun_cli.__file__).resolve().parent / "rerun"


def grpc_url(port: int, host: str = "127.0.0.1") -> str:
    """The address a process streams its part of the recording to."""
    return f"rerun+http://{host}:{port}/proxy"


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _end_with_parent() -> None:
    """Run in the child between fork and exec (only from a process with no other threads yet)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def _wait_listening(proc: subprocess.Popen, port: int, what: str) -> None:
    deadline = time.monotonic() + PORT_WAIT_WALL_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} ended at start (exit {proc.returncode})")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"{what} not listening on port {port} after {PORT_WAIT_WALL_S:g} s")


@dataclass
class RerunProcess:
    """One rerun process of ours: its pid, the gRPC address it takes streams on, what a person opens, and for the
    recorder the file it writes."""

    proc: subprocess.Popen
    url: str
    address: str = ""
    saves: Path | None = None

    def stop(self, grace: float = 5.0) -> None:
        """SIGTERM (the recorder writes as it receives, so nothing is lost), then kill if it outlives ``grace``;
        then the recorder's file is sealed."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.saves is not None:
            seal(self.saves)
            self.saves = None


def seal(path: Path) -> bool:
    """Rewrite a recording the recorder streamed as rerun's ``rrd merge`` writes one: the same rows, ending in the
    footer that ``rerun --save`` does not write when it is stopped (without it ``rerun rrd verify`` fails and every
    reader scans the whole file). The file stays as it was if that fails; whether it was sealed."""
    if not path.is_file():
        return False
    sealed = path.with_name(path.name + ".sealing")
    try:
        done = subprocess.run([str(rerun_binary()), "rrd", "merge", str(path), "-o", str(sealed)],
                              stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=SEAL_WALL_S,
                              env={**os.environ, "RUST_LOG": "warn"})
        why = "" if done.returncode == 0 else (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired) as exc:
        why = str(exc)
    if why:
        sealed.unlink(missing_ok=True)
        log.warning("%s left unsealed (readers scan it whole): %s", path, why)
        return False
    os.replace(sealed, path)
    return True


def _start(args: list[str], log_path: Path | None, port: int, what: str, *, bind: str = "127.0.0.1"
           ) -> subprocess.Popen:
    out = log_path.open("w", encoding="utf-8") if log_path is not None else subprocess.DEVNULL
    try:
        proc = subprocess.Popen(
            [str(rerun_binary()), "--bind", bind, *args], stdin=subprocess.DEVNULL, stdout=out,
            stderr=subprocess.STDOUT, env={**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")},
            preexec_fn=_end_with_parent,
        )
    finally:
        if log_path is not None:
            out.close()  # type: ignore[union-attr]  # the child holds its own copy
    try:
        _wait_listening(proc, port, what)
    except RuntimeError:
        proc.kill()
        proc.wait()
        raise
    return proc


def start_recorder(out_dir: Path, port: int | None = None, bind: str = "127.0.0.1") -> RerunProcess:
    """The run's recorder, writing ``out_dir/recording.rrd``; ``bind`` 0.0.0.0 takes processes on other hosts."""
    port = port or free_port()
    proc = _start(["--port", str(port), "--save", str(out_dir / RECORDING_FILE)], out_dir / "recorder.log", port,
                  "the rerun recorder", bind=bind)
    return RerunProcess(proc, grpc_url(port), saves=out_dir / RECORDING_FILE)


def start_viewer(source: Path | None = None, *, web: bool | None = None, web_port: int | None = None,
                 log_path: Path | None = None) -> RerunProcess:
    """A viewer on ``source`` (a recording file), or a live one processes stream to (``url``) when ``source`` is
    None. ``web``: the web viewer (default: when there is no display), its page at ``address``."""
    web = not has_display() if web is None else web
    port = free_port()
    if not web:
        proc = _start(["--port", str(port), *([str(source)] if source else [])], log_path, port, "the rerun viewer")
        return RerunProcess(proc, grpc_url(port), "a rerun window")
    page = web_port or free_port()
    args = ["--web-viewer", "--web-viewer-port", str(page), "--port", str(port), *([str(source)] if source else [])]
    proc = _start(args, log_path, page, "the rerun web viewer")
    address = f"http://127.0.0.1:{page}/?url=" + urllib.parse.quote(grpc_url(port).replace("/proxy", "/relay"),
                                                                      safe="")
    return RerunProcess(proc, grpc_url(port), address)


def layout(robots: list[str], people: tuple[str, ...] = ()) -> Layout:
    """The viewer's default layout of a run: the world in 3D beside each robot's head camera, every teammate's
    tree, the activation and grasp-score series, and the logs."""
    from bus.blueprint import Container, Layout, View
    from bus.recording import EVENTS, SIM, camera_image, tree_graph

    cameras = tuple(View("2D", f"{r} camera", f"cameras/{r}", (f"+ {camera_image(r, 'segmentation')}",))
                    for r in robots)
    trees = tuple(View("Graph", f"{r}'s tree", tree_graph(r)) for r in (*robots, *people))
    return Layout(Container("horizontal", (
        Container("vertical", (View("3D", "world", "world"), Container("horizontal", cameras)), (3, 1)),
        Container("vertical", (Container("horizontal", trees), View("TimeSeries", "activation", "activation"),
                               View("TimeSeries", "grasp scores", "scores"))),
        Container("vertical", (View("TextLog", "events", EVENTS),
                               View("TextLog", "claims, commands, dialogs", "logs", ("+ logs/**", f"- {EVENTS}")))),
    ), (3, 3, 2)), timeline=SIM)
