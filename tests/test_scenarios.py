"""Scenario files: the shipped ones load; each kind of defect gives one line naming file, field and problem, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from scenarios.schema import SHIPPED, ScenarioError, load_scenario

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent
BASE = yaml.safe_load((SHIPPED / "multi-robot-1.yaml").read_text())


def shipped() -> list[Path]:
    return sorted(SHIPPED.glob("*.yaml"))


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.name)
def test_shipped_scenarios_load(path: Path) -> None:
    s = load_scenario(path)
    assert s.behaviors()
    for b in s.behaviors():
        assert b.object in s.objects


def _mutated(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(yaml.safe_dump(BASE))
    mutate(data)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _set(path: list, value):
    def mutate(data):
        node = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return mutate


CASES = {
    "unknown node type": (
        _set(["task", "children", 0, "type"], "XOR"), "task.children[0].type", "unknown node type 'XOR'",
    ),
    "duplicate node name": (
        _set(["task", "children", 1, "name"], "tea"), "task.children[1].name", "duplicate node name 'tea'",
    ),
    "empty THEN": (_set(["task", "children", 0, "children"], []), "task.children[0]", "at least one child"),
    "missing object": (
        _set(["task", "children", 0, "children", 0, "object"], "spoon"),
        "task.children[0].children[0].object",
        "no object 'spoon'",
    ),
    "bad number": (_set(["objects", "cup", "mass"], -1), "objects.cup.mass", "greater than 0"),
    "negative park": (_set(["world", "park_s"], -2.0), "world.park_s", "greater than or equal to 0"),
    "not a number": (_set(["objects", "cup", "size"], [0.06, "wide", 0.09]), "objects.cup.size[1]", "valid number"),
    "unknown field": (_set(["objects", "cup", "colour"], "red"), "objects.cup.colour", "Extra inputs"),
}


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_malformed_scenario_names_file_field_and_problem(tmp_path: Path, case: str) -> None:
    mutate, field, problem = CASES[case]
    bad = _mutated(tmp_path, mutate)
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    msg = str(info.value)
    assert msg.startswith(f"{bad}: {field}: "), msg
    assert problem in msg, msg
    assert "\n" not in msg


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_validate_cli_one_line_exit_2(tmp_path: Path) -> None:
    bad = _mutated(tmp_path, CASES["unknown node type"][0])
    r = _cli("validate", str(bad))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "task.children[0].type" in lines[0] and str(bad) in lines[0], r.stderr
    assert "Traceback" not in r.stderr + r.stdout


def test_invalid_yaml_and_missing_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text("task: [unclosed\n")
    for path in (broken, tmp_path / "absent.yaml"):
        r = _cli("validate", str(path))
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    r = _cli("run", str(tmp_path / "list.yaml"))
    assert r.returncode == 2 and "top level" in r.stderr


def test_validate_ok_and_tree_prints_every_node() -> None:
    r = _cli("validate", str(SHIPPED / "multi-robot-1.yaml"))
    assert r.returncode == 0 and "ok" in r.stdout
    r = _cli("tree", "multi-robot-1")
    assert r.returncode == 0
    for label in ("AND set-table", "THEN tea", "OR fruit", "PLACE-orange", "PLACE-burger"):
        assert label in r.stdout
