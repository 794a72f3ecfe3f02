"""The achieved-speed meter the launcher reports from: figures, the one slow warning, the busiest process."""

from __future__ import annotations

import os
import subprocess

import pytest

from agents.speed import SpeedMeter, busiest, cpu_seconds, descendants, team_speed


def _feed(meter: SpeedMeter, rate: float, wall_from: float, wall_to: float, sim_from: float = 0.0) -> float:
    """World states every 0.1 wall s at ``rate`` simulated s per wall s; the last simulated time."""
    sim, wall = sim_from, wall_from
    while wall <= wall_to + 1e-9:
        meter.observe(wall, sim)
        wall, sim = wall + 0.1, sim + 0.1 * rate
    return sim


def test_recent_and_overall_speed() -> None:
    meter = SpeedMeter(asked=10.0)
    assert meter.recent() is None and meter.overall() is None
    sim = _feed(meter, 10.0, 0.0, 10.0)
    _feed(meter, 2.0, 10.1, 20.0, sim)
    assert meter.recent() == pytest.approx(2.0, rel=0.05)  # the last window only
    assert meter.overall() == pytest.approx(6.0, rel=0.05)  # 120 simulated s in 20 wall s


def test_overall_speed_counts_from_the_teams_start() -> None:
    meter = SpeedMeter(asked=10.0)
    sim = _feed(meter, 10.0, 0.0, 5.0)  # the world alone while the teammates start
    meter.restart()
    assert meter.overall() is None
    _feed(meter, 4.0, 5.1, 15.0, sim)
    assert meter.overall() == pytest.approx(4.0, rel=0.02) and meter.recent() == pytest.approx(4.0, rel=0.02)


def test_warns_once_after_running_slow_long_enough() -> None:
    meter = SpeedMeter(asked=10.0, slow_for_wall_s=5.0)
    sim = _feed(meter, 9.0, 0.0, 8.0)  # 90 % of the asked speed: not slow
    assert not meter.warn_due(8.0)
    _feed(meter, 3.0, 8.1, 30.0, sim)
    due = [w for w in (9.0, 12.0, 15.0, 20.0, 25.0, 30.0) if meter.warn_due(w)]
    assert len(due) == 1 and due[0] >= 8.1 + 5.0 - 1.0


def test_no_warning_when_a_slow_spell_is_short() -> None:
    meter = SpeedMeter(asked=10.0, window_wall_s=2.0, slow_for_wall_s=5.0)
    sim = _feed(meter, 10.0, 0.0, 10.0)
    sim = _feed(meter, 1.0, 10.1, 13.0, sim)  # 3 s slow
    _feed(meter, 10.0, 13.1, 30.0, sim)
    assert not any(meter.warn_due(w / 10) for w in range(100, 301))


def test_an_overtaken_state_is_ignored() -> None:
    meter = SpeedMeter(asked=1.0)
    _feed(meter, 1.0, 0.0, 5.0)
    meter.observe(5.05, 1.0)  # arrived late, older than what was seen
    assert meter.recent() == pytest.approx(1.0, rel=0.05)


def test_busiest_names_the_process_that_used_most_cpu() -> None:
    before = {"world": 10.0, "grasp-pr2": 5.0, "pr2": 1.0}
    after = {"world": 12.0, "grasp-pr2": 9.0, "pr2": 1.1, "new": 50.0}
    assert busiest(before, after, 5.0) == ("grasp-pr2", pytest.approx(0.8))
    assert busiest({}, after, 5.0) is None


def test_cpu_seconds_reads_this_process() -> None:
    before = cpu_seconds(os.getpid())
    assert before is not None
    sum(i * i for i in range(2_000_000))  # burn some CPU
    after = cpu_seconds(os.getpid())
    assert after is not None and after > before
    assert cpu_seconds(2**22 + 12345) is None  # no such pid


def test_descendants_include_a_child_and_not_the_parent() -> None:
    child = subprocess.Popen(["sleep", "30"])
    try:
        below = descendants(os.getpid())
        assert below[0] == os.getpid() and child.pid in below
        assert os.getppid() not in below
    finally:
        child.kill()
        child.wait()


def test_a_runs_speed_is_its_teams_between_the_first_and_last_event() -> None:
    events = [
        {"t": 2.0, "agent": "pr2", "node": "PLACE-cup", "state": "inactive", "sim_time": 30.0},
        {"t": 3.0, "kind": "question", "agent": "pr2"},  # no simulated time: not counted
        {"t": 4.0, "agent": "pr2", "node": "PLACE-cup", "state": "working", "sim_time": 36.0},
        {"t": 6.0, "agent": "baxter", "node": "PLACE-cup", "state": "done", "sim_time": 42.0},
    ]
    assert team_speed(events) == pytest.approx(3.0)
    assert team_speed(events[:2]) is None
