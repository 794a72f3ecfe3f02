"""A run's recording.rrd, read back: every process logged into the one recording of the run, and ``hrteam view``
serves it in rerun's web viewer. One real ``hrteam run`` of the small two-robot task feeds every test here."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path

import pytest

from agents.viewer import rerun_binary
from bus import recording as paths
from scenarios.schema import load_scenario
from tests.conftest import processes_with
from tests.rrd import entity_rows

ROOT = Path(__file__).resolve().parent.parent
SMALL = ROOT / "tests" / "scenarios" / "two-robots-small.yaml"
SCENARIO = load_scenario(SMALL)
ROBOTS = [t.name for t in SCENARIO.teammates]
BEHAVIORS = [b.label for b in SCENARIO.behaviors()]


class Recorded:
    """A recording's rows by entity path (without the leading /), each a dict of its columns."""

    def __init__(self, path: Path) -> None:
        from rerun.chunk import RrdReader

        self.stores = [(s.application_id, s.recording_id) for s in RrdReader(path).recordings()]
        self.rows = entity_rows(path)

    def texts(self, path: str) -> list[str]:
        return [t for row in self.rows.get(path, []) for t in (row.get("TextLog:text") or [])]

    def sim_span(self, path: str) -> tuple[float, float]:
        secs = [row["sim"] / 1e9 for row in self.rows.get(path, []) if row.get("sim") is not None]
        return (min(secs), max(secs)) if secs else (float("nan"), float("nan"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run, with --view: the live web viewer's page is served while the team works."""
    out = tmp_path_factory.mktemp("recorded") / "run"
    team = "rec" + uuid.uuid4().hex[:8]
    run = subprocess.Popen(
        [sys.executable, "-m", "cli", "run", str(SMALL), "--speed", "10", "--out", str(out), "--team", team,
         "--timeout", "150", "--view"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        assert run.stdout is not None
        line = run.stdout.readline()
        assert line.startswith("hrteam: viewer: http://127.0.0.1:"), line
        with urllib.request.urlopen(line.split("viewer: ", 1)[1].strip(), timeout=10) as page:
            assert page.status == 200
        rest, _ = run.communicate(timeout=200)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, line + rest
    page_port = line.split("http://127.0.0.1:", 1)[1].split("/", 1)[0]
    assert processes_with(str(out)) == [], "the recorder outlived the run"
    assert processes_with(f"--web-viewer-port {page_port}") == [], "the viewer outlived the run"
    return out


@pytest.fixture(scope="module")
def recorded(run_dir: Path) -> Recorded:
    return Recorded(run_dir / "recording.rrd")


@pytest.mark.timeout(240)
def test_every_process_logs_into_the_one_recording_of_the_run(run_dir: Path, recorded: Recorded) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    assert recorded.stores == [("hrteam", summary["recording"]["run_id"])]
    for robot in ROBOTS:
        for b in BEHAVIORS:
            assert recorded.rows.get(paths.activation(robot, b, "potential")), f"{robot}: no potential of {b}"
            assert recorded.rows.get(paths.activation(robot, b, "level")), f"{robot}: no level of {b}"
        assert recorded.rows.get(paths.tree_graph(robot)), f"{robot}: no tree graph"
        assert any("won" in t for t in recorded.texts(paths.claims_log(robot))) or robot not in summary[
            "allocation"].values(), f"{robot} worked, but no claim of its was recorded won"
        for obj in SCENARIO.objects:
            assert recorded.rows.get(paths.crop_cloud(robot, obj)), f"grasp-{robot}: no crop of {obj}"
        assert any(recorded.rows.get(paths.published_grasp(robot, o)) for o in SCENARIO.objects), \
            f"grasp-{robot} published no grasp"
    placed = [t for r in ROBOTS for t in recorded.texts(paths.commands_log(r)) if ": placed" in t]
    assert len(placed) == len(summary["allocation"]), placed
    events = recorded.texts(paths.EVENTS)
    for b, who in summary["allocation"].items():
        assert any(f"node={b} state=done" in e and f"agent={who}" in e for e in events), f"no done event of {b}"
    assert recorded.rows.get(paths.SUMMARY)


@pytest.mark.timeout(60)
def test_the_recording_is_sealed_as_rerun_writes_a_file(run_dir: Path) -> None:
    """The recorder streams to the file and leaves it without rerun's footer when stopped; the run seals it."""
    path = run_dir / "recording.rrd"
    verified = subprocess.run([str(rerun_binary()), "rrd", "verify", str(path)], capture_output=True, text=True,
                              timeout=50)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert not list(run_dir.glob("*.sealing")), "the rewritten file was left beside the recording"


@pytest.mark.timeout(240)
def test_the_world_is_recorded_over_the_whole_run(run_dir: Path, recorded: Recorded) -> None:
    """Every object's pose from before the first claim on (a pose is logged again only when it moved), its last
    one where the run left it: every placed object at its goal. Every arm's links."""
    events = recorded.sim_span(paths.EVENTS)
    placed = {b.object for b in SCENARIO.behaviors() if b.label in json.loads(
        (run_dir / "summary.json").read_text())["allocation"]}
    for name, spec in SCENARIO.objects.items():
        rows = [r for r in recorded.rows[paths.world_object(name)] if r.get("Transform3D:translation")]
        assert rows and min(r["sim"] for r in rows) / 1e9 <= events[0], name
        x, y, _ = max(rows, key=lambda r: r["sim"])["Transform3D:translation"][0]
        goal = spec.goal if name in placed else spec.start
        assert abs(x - goal[0]) < 0.05 and abs(y - goal[1]) < 0.05, (name, (x, y), goal)
    for robot in ROBOTS:
        links = [p for p in recorded.rows if p.startswith(f"world/robots/{robot}/links/")]
        assert len(links) >= 8, links


@pytest.mark.timeout(240)
def test_hrteam_view_serves_the_recorded_run_in_the_web_viewer(run_dir: Path) -> None:
    viewer = subprocess.Popen([sys.executable, "-m", "cli", "view", str(run_dir), "--web"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert viewer.stdout is not None
        line = viewer.stdout.readline()
        assert "http://127.0.0.1:" in line, line
        address = line.split(" at ", 1)[1].split(";", 1)[0]
        with urllib.request.urlopen(address, timeout=10) as page:
            assert page.status == 200 and b"rerun" in page.read().lower()
        assert processes_with(str(run_dir / "recording.rrd")), "no viewer process on the recording"
    finally:
        viewer.send_signal(signal.SIGINT)
        viewer.wait(15)
    assert viewer.returncode == 0
    deadline = time.monotonic() + 5
    while processes_with(str(run_dir / "recording.rrd")) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_with(str(run_dir / "recording.rrd")) == [], "the viewer outlived hrteam view"


@pytest.mark.timeout(60)
def test_logging_never_waits_for_a_recorder_that_takes_nothing() -> None:
    """A recorder that accepts the connection and never reads (a stalled viewer): a teammate's logging returns at
    once all the same, and closing gives up after its bound instead of hanging the process's exit."""
    import socket
    import threading

    import numpy as np

    from bus.recording import FLUSH_WALL_S, Recording

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    held: list[socket.socket] = []
    threading.Thread(target=lambda: held.append(server.accept()[0]), daemon=True).start()
    rec = Recording("stalled", [f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy"], "test")
    try:
        cloud = np.random.default_rng(0).random((50_000, 3), dtype=np.float32)  # 600 kB an entry
        t0 = time.monotonic()
        for i in range(100):
            rec.log("world/cloud", rec.archetypes.Points3D(cloud), sim_s=0.01 * i)
        logged = time.monotonic() - t0
        t0 = time.monotonic()
        rec.close()
        closed = time.monotonic() - t0
    finally:
        server.close()
        for s in held:
            s.close()
    assert logged < 20.0, f"60 MB of logging took {logged:.1f} s: it waited for the recorder"
    assert closed < FLUSH_WALL_S + 5.0, closed
