"""Several hosts on one machine: network namespaces wired by veth links to a bridge in a hub namespace.

Used by the multi-host test so that every process has its own network stack and reaches the others only over
real TCP across the bridge. Nothing is created in the root namespace. Names carry this process's pid, so
parallel or leftover runs never clash; every process started here is ended by its pid, then everything still
inside the namespaces (``ip netns pids``), then the namespaces are deleted — on success, failure, Ctrl-C and
SIGTERM alike.
"""

from __future__ import annotations

import ctypes
import itertools
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any

PR_SET_PDEATHSIG = 1
PREFIX = "hrt"
_NAME = re.compile(rf"^{PREFIX}(\d+)n\d+-")
_counter = itertools.count(1)


class NetnsError(RuntimeError):
    """A namespace, link or impairment could not be set up; the message carries the command and its stderr."""


def sh(args: Sequence[str], check: bool = True, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    """Run one set-up command; a failure raises with the command line and what it said."""
    r = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    if check and r.returncode != 0:
        raise NetnsError(f"`{' '.join(args)}` failed ({r.returncode}): {(r.stderr or r.stdout).strip()}")
    return r


def unavailable() -> str | None:
    """Why network namespaces cannot be created here, or None when they can (tried, not guessed)."""
    if os.geteuid() != 0:
        return "network namespaces need root (run the test as root)"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    probe = f"{PREFIX}{os.getpid()}n0-probe"
    r = sh(["ip", "netns", "add", probe], check=False)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    sh(["ip", "netns", "del", probe], check=False)
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def namespaces() -> list[str]:
    """Every network namespace name on this machine."""
    r = sh(["ip", "netns", "list"], check=False)
    return [line.split()[0] for line in r.stdout.splitlines() if line.strip()]


def ns_pids(ns: str) -> list[int]:
    r = sh(["ip", "netns", "pids", ns], check=False)
    return [int(x) for x in r.stdout.split() if x.isdigit()]


def sweep_leftovers() -> list[str]:
    """Delete namespaces this module made in runs whose process is gone and that hold no process; returns them."""
    gone = []
    for ns in namespaces():
        m = _NAME.match(ns)
        if m and not _alive(int(m.group(1))) and not ns_pids(ns):
            sh(["ip", "netns", "del", ns], check=False)
            gone.append(ns)
    return gone


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM if the test process dies without cleaning up."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Network:
    """``hosts`` namespaces (eth0 = 10.X.Y.i/24, loopback up) on one bridge in a hub namespace.

    ``with Network(3) as net: net.run(net.hosts[0], [...])``; ``net.ip(host)`` is a host's address.
    """

    def __init__(self, hosts: int, root: Path | None = None) -> None:
        if hosts < 1 or hosts > 250:
            raise ValueError("between 1 and 250 hosts")
        pid = os.getpid()
        self.run_id = f"{PREFIX}{pid}n{next(_counter)}"
        self.hub = f"{self.run_id}-hub"
        self.hosts = [f"{self.run_id}-h{i}" for i in range(1, hosts + 1)]
        self.subnet = f"10.{200 + (pid >> 8) % 50}.{pid % 256}"
        self.root = root or Path(__file__).resolve().parent.parent
        self.procs: list[tuple[str, subprocess.Popen[str]]] = []
        self.made: list[str] = []
        self.impairments: list[str] = []
        self._logs: list[IO[str]] = []
        self._old_sigterm: Any = None

    # ------------------------------------------------------------------ set-up
    def ip(self, host: str) -> str:
        return f"{self.subnet}.{self.hosts.index(host) + 1}"

    def _add(self, ns: str) -> None:
        sh(["ip", "netns", "add", ns])
        self.made.append(ns)
        sh(["ip", "-n", ns, "link", "set", "lo", "up"])

    def build(self) -> Network:
        """Create the hub with its bridge, then each host with a veth into the bridge."""
        sweep_leftovers()
        self._add(self.hub)
        sh(["ip", "-n", self.hub, "link", "add", "br0", "type", "bridge"])
        sh(["ip", "-n", self.hub, "link", "set", "br0", "up"])
        for i, host in enumerate(self.hosts, start=1):
            self._add(host)
            port = f"v{i}"
            sh(["ip", "-n", self.hub, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", host])
            sh(["ip", "-n", self.hub, "link", "set", port, "master", "br0", "up"])
            sh(["ip", "-n", host, "addr", "add", f"{self.ip(host)}/24", "dev", "eth0"])
            sh(["ip", "-n", host, "link", "set", "eth0", "up"])
        return self

    def __enter__(self) -> Network:
        if threading.current_thread() is threading.main_thread():
            self._old_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm)
        try:
            return self.build()
        except BaseException:
            self.close()
            raise

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    # ------------------------------------------------------------------ impairments
    def drop(self, host: str, probability: float) -> None:
        """Drop each packet arriving on the host's eth0 with ``probability`` (iptables statistic match)."""
        if shutil.which("iptables") is None:
            raise NetnsError("iptables is not installed (apt-get install iptables)")
        sh(["ip", "netns", "exec", host, "iptables", "-w", "-A", "INPUT", "-i", "eth0", "-m", "statistic",
            "--mode", "random", "--probability", f"{probability:.4f}", "-j", "DROP"])
        self.impairments.append(f"{host}: drop {probability:.0%} in")

    def dropped(self, host: str) -> int:
        """Packets the host's loss rule has dropped so far (0 without one)."""
        if shutil.which("iptables") is None:
            return 0
        r = sh(["ip", "netns", "exec", host, "iptables", "-w", "-L", "INPUT", "-v", "-n", "-x"], check=False)
        return sum(int(f[0]) for f in (line.split() for line in r.stdout.splitlines())
                   if len(f) > 2 and f[0].isdigit() and f[2] == "DROP" and "statistic" in " ".join(f))

    def netem(self, host: str, delay_ms: float, jitter_ms: float = 0.0) -> bool:
        """Delay what the host sends on eth0 with netem; False (and nothing changed) where the kernel has no netem."""
        args = ["tc", "-n", host, "qdisc", "replace", "dev", "eth0", "root", "netem", "delay", f"{delay_ms}ms"]
        if jitter_ms > 0:
            args.append(f"{jitter_ms}ms")
        if shutil.which("tc") is None or sh(args, check=False).returncode != 0:
            return False
        self.impairments.append(f"{host}: netem {delay_ms:.0f} ± {jitter_ms:.0f} ms out")
        return True

    # ------------------------------------------------------------------ processes
    def run(self, host: str, args: Sequence[str], log: Path, name: str | None = None,
            stdin: int | IO[Any] | None = subprocess.DEVNULL) -> subprocess.Popen[str]:
        """Start ``args`` inside ``host`` (``ip netns exec`` execs it, so the pid is the program's own)."""
        if host not in self.hosts and host != self.hub:
            raise ValueError(f"not one of this network's namespaces: {host}")
        out = log.open("w", encoding="utf-8")
        self._logs.append(out)
        proc = subprocess.Popen(
            ["ip", "netns", "exec", host, *args], cwd=self.root, stdin=stdin, stdout=out, stderr=subprocess.STDOUT,
            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=_die_with_parent,
        )
        self.procs.append((name or Path(args[0]).name, proc))
        return proc

    def stop(self, proc: subprocess.Popen[str], grace: float = 5.0) -> int:
        """End one process by its pid: SIGTERM, then SIGKILL after ``grace`` seconds; its exit code."""
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def close(self, grace: float = 5.0) -> None:
        """Every process by pid (SIGTERM, all at once, then SIGKILL), stragglers in the namespaces, the namespaces;
        a Ctrl-C or SIGTERM meanwhile is held until the clean-up is done, then raised."""
        held: list[int] = []
        previous: dict[signal.Signals, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, lambda n, _f: held.append(n))
            if self._old_sigterm is not None:
                previous[signal.SIGTERM] = self._old_sigterm
                self._old_sigterm = None
        try:
            self._clean(grace)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if held:
            raise KeyboardInterrupt(f"signal {held[0]} during clean-up")

    def _clean(self, grace: float) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for _, p in self.procs:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for ns in reversed(self.made):
            for pid in ns_pids(ns):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for ns in reversed(self.made):
            for _ in range(50):
                if not ns_pids(ns):
                    break
                time.sleep(0.05)
            sh(["ip", "netns", "del", ns], check=False)
        self.made.clear()
        for f in self._logs:
            f.close()
        self._logs.clear()

    def left(self) -> list[str]:
        """This network's namespaces that still exist (empty after ``close``)."""
        return [ns for ns in namespaces() if ns.startswith(f"{self.run_id}-")]
