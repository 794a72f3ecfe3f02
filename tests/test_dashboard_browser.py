"""The dashboard in a real browser (headless Debian chromium driven by playwright) against a real team run: the
page follows the run (the trees change as behaviors finish), a person is played from it (a choice, then the answer
to the robot's question) and the run's record has that answer; then ``hrteam dashboard RUN_DIR`` shows the
finished run from its files. One run serves every assertion.

``HRTEAM_DASHBOARD_SHOT=PATH`` also writes the page, with the robot's question on it, to PATH (the README's
``tests/screenshots/dashboard.png`` is made so).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from bus.config import free_port
from tests.conftest import ROOT, Procs

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (Debian: apt-get install "
                                                          "chromium); the browser tests need it")
SCENARIO = ROOT / "tests" / "scenarios" / "one-robot-one-person.yaml"
SPEED = "1"


def _up(port: int, proc: subprocess.Popen, timeout: float, log: Path) -> str:
    """Wait until ``proc`` serves on ``port``; its URL."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return f"http://127.0.0.1:{port}/"
        except OSError:
            assert proc.poll() is None, f"exited {proc.returncode}: {log.read_text()}"
            assert time.monotonic() < deadline, f"nothing served on {port}: {log.read_text()}"
            time.sleep(0.05)


def _state(page, agent: str, node: str) -> str | None:
    return page.evaluate("([a, n]) => { const e = document.querySelector(`li.node[data-agent='${a}']"
                         "[data-node='${n}']`); return e ? e.dataset.state : null; }", [agent, node])


@pytest.mark.timeout(150)
def test_dashboard_follows_the_run_and_plays_a_person(tmp_path: Path, procs: Procs) -> None:
    from playwright.sync_api import sync_playwright

    out, port, team = tmp_path / "run", free_port(), "dash" + uuid.uuid4().hex[:8]
    log = tmp_path / "launcher.out"
    launcher = procs.python("-m", "cli", "run", "--no-record", str(SCENARIO), "--speed", SPEED, "--seed", "1",
                            "--out", str(out), "--team", team, "--timeout", "120", "--human", "person=web",
                            "--dashboard-port", str(port), stdout=log.open("w"), stderr=subprocess.STDOUT)
    url = _up(port, launcher, 30, log)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 860})
            page.goto(url)
            # the person is offered the cup while baxter works on it: a person may still turn to it
            page.wait_for_function("() => { const p = dashboard.state && dashboard.state.prompts.person;"
                                   " return p && p.contested['PLACE-cup'] === 'baxter'; }", timeout=60_000)
            assert _state(page, "baxter", "PLACE-cup") == "working"
            assert _state(page, "baxter", "PLACE-sugar") != "done"
            page.click("button.choice[data-node='PLACE-cup']")
            # baxter sees the hand turn to its cup, stops and asks; the page counts the dialog's timeout down
            page.wait_for_selector("#yes-person", timeout=20_000)
            countdown = page.inner_text(".person .countdown")
            assert "left to answer" in countdown or "no longer waits" in countdown, countdown
            page.wait_for_function("() => dashboard.tables > 3 && Object.keys(dashboard.table.hands).length > 0")
            shot = tmp_path / "dashboard.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 20_000
            if os.environ.get("HRTEAM_DASHBOARD_SHOT"):
                shutil.copyfile(shot, os.environ["HRTEAM_DASHBOARD_SHOT"])
            page.click("#yes-person")
            # the trees follow the run to its end: the person places the cup, baxter the sugar
            page.wait_for_function("() => document.querySelector(\"li.node[data-agent='baxter']"
                                   "[data-node='PLACE-sugar']\").dataset.state === 'done'", timeout=60_000)
            page.wait_for_function("() => dashboard.state.ended !== null", timeout=60_000)
            assert page.evaluate("dashboard.state.ended") == "complete"
            assert [c["status"] for c in page.evaluate("dashboard.clicks")] == [200, 200]
            assert launcher.wait(30) == 0, log.read_text()

            summary = json.loads((out / "summary.json").read_text())
            assert summary["success"] is True, summary
            assert summary["allocation"]["PLACE-cup"] == "person", summary
            assert summary["people"]["dialogs"]["continue"] == 1, summary["people"]
            assert summary["people"]["dialogs"]["timed_out"] == 0, summary["people"]
            answers = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
            answers = [r for r in answers if r.get("kind") == "answer"]
            assert [(a["agent"], a["decision"], a["timed_out"]) for a in answers] == [("person", "continue", False)]

            # the finished run, from its files
            port2 = free_port()
            log2 = tmp_path / "dashboard.out"
            replay = procs.python("-m", "cli", "dashboard", str(out), "--port", str(port2), stdout=log2.open("w"),
                                  stderr=subprocess.STDOUT)
            page.goto(_up(port2, replay, 30, log2))
            page.wait_for_function("() => dashboard.state && dashboard.state.ended === 'complete'", timeout=20_000)
            assert _state(page, "baxter", "PLACE-sugar") == "done" and _state(page, "person", "PLACE-cup") == "done"
            assert "continue" in page.inner_text("#dialogs")
            assert page.evaluate("dashboard.state.live") is False
            assert page.evaluate("dashboard.state.done") == 2
        finally:
            browser.close()
