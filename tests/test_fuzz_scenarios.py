"""Hostile scenario files against ``load_scenario`` (what ``hrteam validate`` and every process read a scenario with)
and the ``hrteam validate`` command itself: the shipped scenarios mutated (keys deleted, types changed, huge numbers,
NaN, deep nesting), random YAML, random bytes and non-UTF-8 text, an empty file, a directory.

Each file either loads or fails the documented way: one line naming the file, the field (when there is one) and the
problem; ``hrteam validate`` exits 0 or 2 and never prints a traceback. Every run replays the same inputs.
"""

from __future__ import annotations

import copy
import io
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cli
from scenarios.schema import SHIPPED, Scenario, ScenarioError, load_scenario
from tests.doc_paths import at, container_at, paths

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent
SHIPPED_FILES = sorted(SHIPPED.glob("*.yaml"))
DOCS = {p.name: yaml.safe_load(p.read_text(encoding="utf-8")) for p in SHIPPED_FILES}
TEXTS = {p.name: p.read_text(encoding="utf-8") for p in SHIPPED_FILES}
FIELDS = sorted(Scenario.model_fields)


def fuzz(examples: int) -> settings:
    """Deterministic, deadline-free hypothesis settings: CI replays exactly the same inputs every run."""
    return settings(
        max_examples=examples, deadline=None, derandomize=True, database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder for the module's fuzzed files (each test overwrites its own file example after example)."""
    return tmp_path_factory.mktemp("scenarios")


# ---------------------------------------------------------------------------------------------- judging
def assert_documented(exc: ScenarioError, path: Path, data: object = None) -> None:
    """The one-line error: ``FILE: FIELD: PROBLEM`` (``FILE: PROBLEM`` for the file as a whole), where FIELD is
    a line of the file or a path into the scenario that starts at one of its top-level keys."""
    msg = str(exc)
    assert len(msg.splitlines()) == 1 and msg == msg.strip(), repr(msg)
    assert exc.file == str(path) and exc.problem.strip(), repr(msg)
    if not exc.path:
        assert msg == f"{path}: {exc.problem}", repr(msg)
        return
    assert msg == f"{path}: {exc.path}: {exc.problem}", repr(msg)
    top = re.split(r"[.\[]", exc.path, maxsplit=1)[0]
    keys = set(data) if isinstance(data, dict) else set()
    assert re.fullmatch(r"line \d+", exc.path) or top in FIELDS or top in keys, repr(msg)


def verdict(path: Path, data: object = None) -> Scenario | ScenarioError:
    """What ``load_scenario`` makes of ``path``: a scenario, or its documented error. Anything else it raises
    propagates and fails the test."""
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        assert_documented(exc, path, data)
        return exc


def validate(path: Path) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of the ``hrteam validate`` command function run in-process on ``path``."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            cli.validate(str(path))
            code = 0
        except typer.Exit as exc:
            code = exc.exit_code
    return code, out.getvalue(), err.getvalue()


def assert_validate_agrees(path: Path, result: Scenario | ScenarioError) -> None:
    """``hrteam validate`` prints the same verdict in one line and exits 2 on an error, 0 otherwise."""
    code, out, err = validate(path)
    if isinstance(result, ScenarioError):
        assert (code, out, err) == (2, "", f"error: {result}\n"), (code, out, err)
    else:
        assert code == 0 and err == "" and out.startswith(f"{path}: ok (") and out.count("\n") == 1, (code, out, err)


# ---------------------------------------------------------------------------------------------- writing files
@dataclass(frozen=True)
class Raw:
    """YAML text spliced in verbatim where a value goes (what ``yaml.safe_dump`` will not write)."""

    text: str


def deep_task(depth: int) -> str:
    """A flow-style task nested ``depth`` THEN nodes deep around one PLACE."""
    text = "{type: PLACE, object: cup}"
    for i in range(depth):
        text = f"{{type: THEN, name: deep{i}, children: [{text}]}}"
    return text


RAW_VALUES = [
    "9" * 5000, "-" + "9" * 4300, "1e400", ".nan", ".inf", "-.inf", "0x1F", "0o17", "1_000", "2001-13-01",
    "2001-02-29", "!!binary 'AAA'", "!!python/object:os.system x", "*nowhere", "&here [*here]", '"unterminated',
    "!!int x", "[" * 100 + "]" * 100, "{a: " * 100 + "1" + "}" * 100, deep_task(40), "|\n  a\n  b",
]


def dumps(doc: object) -> str:
    """YAML text of ``doc`` with every ``Raw`` value spliced in verbatim."""
    raws: list[str] = []

    def swap(v: object) -> object:
        if isinstance(v, Raw):
            raws.append(v.text)
            return f"RAWVALUE{len(raws) - 1}X"
        if isinstance(v, dict):
            return {k: swap(x) for k, x in v.items()}
        if isinstance(v, list):
            return [swap(x) for x in v]
        return v

    text = yaml.safe_dump(swap(doc), allow_unicode=True, width=1_000_000, sort_keys=False, default_flow_style=True)
    for i, raw in enumerate(raws):
        text = text.replace(f"RAWVALUE{i}X", raw, 1)
    return text


KEYS = (
    st.sampled_from([*FIELDS, "cup", "type", "children", "object", "colour", "cup\nsaucer", "a: b", "", " "])
    | st.text(max_size=8)
)
SCALARS = (
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10)
    | st.sampled_from([
        10**400, -(10**300), 1e308, -1e308, 5e-324, "XOR", "PLACE", "THEN", "sideways", "cup", "\u2028", "\x85",
    ])
    | st.sampled_from([Raw(t) for t in RAW_VALUES])
)
VALUES = st.recursive(
    SCALARS, lambda kids: st.lists(kids, max_size=5) | st.dictionaries(KEYS, kids, max_size=5), max_leaves=12,
)


def out_of_range(number: int | float) -> list[object]:
    """Numbers to put where ``number`` was: negated, scaled past any range, huge, NaN, infinite, zero."""
    scaled = [-number, number * 1e300] if abs(number) < 1e300 else [-number]
    return [*scaled, 10**400, float("nan"), float("inf"), 0, Raw("9" * 5000)]


@st.composite
def mutated(draw: st.DrawFn, doc: object) -> object:
    """A shipped scenario with one to three keys deleted, retyped, made huge, NaN, deeply nested or added."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths(doc)))
        target = at(doc, path)
        op = draw(st.sampled_from(["delete", "replace", "extra", "grow", "number", "retype"]))
        parent = container_at(doc, path[:-1]) if path else None
        if op == "delete" and parent is not None:
            del parent[path[-1]]
            continue
        if op == "extra" and isinstance(target, dict):
            target[draw(KEYS)] = copy.deepcopy(draw(VALUES))
            continue
        if op == "grow" and isinstance(target, list) and target:
            value: object = copy.deepcopy(target * draw(st.sampled_from([2, 20, 300])))
        elif op == "number" and isinstance(target, (int, float)) and not isinstance(target, bool):
            value = draw(st.sampled_from(out_of_range(target)))
        elif op == "retype":
            value = draw(st.sampled_from([str(target), [target], {"value": target}, None, True]))
        else:
            value = copy.deepcopy(draw(VALUES))
        if parent is not None:
            parent[path[-1]] = value
        else:
            doc = value
    return doc


def write(path: Path, content: str | bytes) -> Path:
    """``path`` holding exactly ``content`` (text as UTF-8)."""
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")
    return path


# ---------------------------------------------------------------------------------------------- in-process fuzzing
@fuzz(120)
@given(name=st.sampled_from(sorted(DOCS)), data=st.data())
def test_mutated_shipped_scenarios(scratch: Path, name: str, data: st.DataObject) -> None:
    """A shipped scenario with keys deleted, values retyped, numbers huge or NaN, lists grown, keys added."""
    doc = data.draw(mutated(DOCS[name]), label="scenario")
    path = write(scratch / "mutated.yaml", dumps(doc))
    assert_validate_agrees(path, verdict(path, doc))


@fuzz(80)
@given(doc=VALUES | st.dictionaries(st.sampled_from(FIELDS) | KEYS, VALUES, max_size=8))
def test_random_yaml_documents(scratch: Path, doc: object) -> None:
    """Random YAML documents, some of them mappings over the scenario's own top-level keys."""
    path = write(scratch / "random.yaml", dumps(doc))
    assert_validate_agrees(path, verdict(path, doc))


YAML_ALPHABET = st.sampled_from(
    list(":-[]{}&*!|>'\"%@`#,?~ \n\t.0123456789eE+") + ["cup", "task", "type", "name", "\u00e9"],
)


@fuzz(80)
@given(text=st.lists(YAML_ALPHABET, max_size=60).map("".join) | st.text(max_size=80))
def test_random_yaml_text(scratch: Path, text: str) -> None:
    """Random text, much of it made of YAML's own punctuation."""
    path = write(scratch / "text.yaml", text)
    assert_validate_agrees(path, verdict(path))


@fuzz(60)
@given(
    name=st.sampled_from(sorted(TEXTS)), cut=st.floats(0, 1),
    encoding=st.sampled_from(["utf-8", "utf-16", "utf-32", "latin-1", "cp1252"]), noise=st.binary(max_size=40),
)
def test_bytes_truncated_or_in_other_encodings(
    scratch: Path, name: str, cut: float, encoding: str, noise: bytes,
) -> None:
    """A shipped file cut at any byte (possibly inside a multi-byte character), in another encoding, with a
    non-ASCII name and random bytes appended."""
    text = TEXTS[name].replace("name: ", "name: caf\u00e9-\u2603-", 1)
    raw = text.encode(encoding, errors="replace")
    content = raw[: int(cut * len(raw))] + noise
    path = write(scratch / "bytes.yaml", content)
    result = verdict(path)
    try:
        content.decode("utf-8")
    except UnicodeDecodeError:
        assert isinstance(result, ScenarioError) and result.problem == "not a UTF-8 text file"
    assert_validate_agrees(path, result)


def alias_deep_task(depth: int) -> str:
    """A task nested ``depth`` deep through YAML anchors, each line shallow (the parser never recurses deeply)."""
    lines = ["  l0: &l0 {type: PLACE, object: cup}"]
    lines += [f"  l{i}: &l{i} {{type: THEN, name: n{i}, children: [*l{i - 1}]}}" for i in range(1, depth)]
    return "anchors:\n" + "\n".join(lines) + f"\ntask: *l{depth - 1}\n"


HEAD = TEXTS["multi-robot-1.yaml"].split("\ntask:")[0] + "\n"
LOADS = "<loads>"
SPECIAL: dict[str, tuple[str | bytes | None, str | None]] = {
    "empty file": ("", "the file must hold a mapping at the top level"),
    "only a comment": ("# nothing here\n", "the file must hold a mapping at the top level"),
    "a list": ("- 1\n- 2\n", "the file must hold a mapping at the top level"),
    "a directory": (None, "Is a directory"),
    "non-UTF-8": ("name: caf\u00e9\n".encode("latin-1"), "not a UTF-8 text file"),
    "deep flow nesting": ("name: x\nobjects: " + "[" * 600 + "]" * 600 + "\n", "nested too deeply"),
    "deep task": (HEAD + "task: " + deep_task(1000) + "\n", "nested too deeply"),
    "deep task through anchors": (HEAD + alias_deep_task(1000), None),
    "cyclic task": (HEAD + "task: &t {type: THEN, name: loop, children: [*t]}\n", None),
    "integer too long": (TEXTS["multi-robot-1.yaml"].replace("mass: 0.20", "mass: " + "9" * 5000), "invalid YAML"),
    "impossible date": (TEXTS["multi-robot-1.yaml"].replace("name: multi-robot-1", "name: 2001-13-01"), "invalid YAML"),
    "huge float": (TEXTS["multi-robot-1.yaml"].replace("mass: 0.20", "mass: 1e400"), "objects.cup.mass"),
    "NaN": (TEXTS["multi-robot-1.yaml"].replace("mass: 0.20", "mass: .nan"), "objects.cup.mass"),
    "key with a line break": (
        dumps({**DOCS["multi-robot-1.yaml"], "objects": {"cup\nsaucer": {"shape": "box"}}}), "objects.cup saucer",
    ),
    "python tag": ("name: !!python/object/apply:os.system [echo hi]\n", "invalid YAML"),
    "wide tree": (HEAD + "task: {type: AND, children: [" + ", ".join(
        f"{{type: THEN, name: t{i}, children: [{{type: PLACE, object: cup, name: p{i}}}]}}" for i in range(500)
    ) + "]}\n", LOADS),
}


@pytest.mark.parametrize("case", list(SPECIAL))
def test_special_files(scratch: Path, case: str) -> None:
    """Files built to break a loader: empty, a directory, nesting past Python's recursion limit, cycles, numbers
    Python cannot build, a line break inside a key, a large valid tree."""
    content, expected = SPECIAL[case]
    path = scratch / f"special-{case.replace(' ', '-')}.yaml"
    if content is None:
        path.mkdir(exist_ok=True)
    else:
        write(path, content)
    result = verdict(path)
    if expected == LOADS:
        assert isinstance(result, Scenario), str(result)
    else:
        assert isinstance(result, ScenarioError), f"{case} loaded"
        assert expected is None or expected in str(result), str(result)
    assert_validate_agrees(path, result)


# ---------------------------------------------------------------------------------------------- the real command
def hrteam() -> list[str]:
    """The installed ``hrteam`` command (the module when no console script is installed)."""
    script = Path(sys.executable).with_name("hrteam")
    return [str(script)] if script.exists() else [sys.executable, "-m", "cli"]


def cli_files(scratch: Path) -> Iterator[Path]:
    """A good file and seven fuzzed ones, each with a different kind of defect."""
    base = DOCS["human-robot.yaml"]
    yield write(scratch / "cli-good.yaml", TEXTS["human-robot.yaml"])
    yield write(scratch / "cli-retyped.yaml", dumps({**base, "teammates": {"pr2": base["teammates"][0]}}))
    yield write(scratch / "cli-huge.yaml", dumps({**base, "world": {"table_top": Raw("9" * 5000)}}))
    yield write(scratch / "cli-deep.yaml", HEAD + "task: " + deep_task(1000) + "\n")
    latin1 = TEXTS["human-robot.yaml"].replace("name: ", "name: caf\u00e9", 1).encode("latin-1")
    yield write(scratch / "cli-latin1.yaml", latin1)
    yield write(scratch / "cli-date.yaml", TEXTS["human-robot.yaml"].replace("name: human-robot", "name: 2001-13-01"))
    newline_key = {**base, "objects": {**base["objects"], "cup\nsaucer": {"shape": "box"}}}
    yield write(scratch / "cli-newline-key.yaml", dumps(newline_key))
    directory = scratch / "cli-directory.yaml"
    directory.mkdir(exist_ok=True)
    yield directory


def test_hrteam_validate_subprocess_on_fuzzed_files(scratch: Path) -> None:
    """The installed ``hrteam validate`` on fuzzed files: exit 0 with one ok line, or exit 2 with one error line on
    stderr naming the file; never a traceback."""
    files = list(cli_files(scratch))
    assert len(files) <= 10
    procs = [subprocess.Popen([*hrteam(), "validate", str(f)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for f in files]
    try:
        outputs = [proc.communicate(timeout=30) for proc in procs]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    codes: dict[str, int] = {}
    for f, proc, (out, err) in zip(files, procs, outputs, strict=True):
        assert "Traceback" not in out + err, (f.name, err)
        assert proc.returncode in (0, 2), (f.name, proc.returncode, err)
        if proc.returncode == 2:
            assert out == "" and len(err.splitlines()) == 1 and err.startswith(f"error: {f}: "), (f.name, err)
        else:
            assert err == "" and out.startswith(f"{f}: ok ("), (f.name, out)
        codes[f.name] = proc.returncode
    assert codes.pop("cli-good.yaml") == 0 and set(codes.values()) == {2}, codes
