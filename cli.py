"""The ``hrteam`` command: launch a team, run single processes, and check scenario files."""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import inspect
import logging
import os
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, cast, get_type_hints

import typer

from scenarios.schema import FaultSpec, Scenario, ScenarioError, TaskNode, load_scenario, resolve

if TYPE_CHECKING:
    from bus.config import BusConfig
    from bus.config import Mode as BusMode
    from bus.faults import FaultPlan
    from bus.recording import Recording
    from bus.security import MemberTls

# Every teammate is its own process on cores the whole team shares: the numeric libraries' own thread pools
# (OpenBLAS under numpy, OpenMP in Open3D) spin on cores the other processes need. One thread each cut a grasp
# module's CPU per frame 2.4x here (paper-1, pr2: 0.80-0.93 s to 0.34-0.37 s), and its wall time with it.
for _pool in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_pool, "1")

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Human and multi-robot teams on one shared task tree.")

ScenarioArg = Annotated[str | None, typer.Argument(help="scenario file, or the name of a shipped scenario")]
Listen = Annotated[list[str] | None, typer.Option("--listen", help="Zenoh endpoint to listen on (repeatable)")]
Connect = Annotated[list[str] | None, typer.Option("--connect", help="Zenoh endpoint to connect to (repeatable)")]
Team = Annotated[str, typer.Option("--team", help="team name; part of every key expression")]
MetricOpt = Annotated[
    str | None, typer.Option("--metric", help="distance or distance-and-grasp (default: the scenario's)")
]
METRICS = ("distance", "distance-and-grasp")
DASHBOARD_PORT = 8765
Latency = Annotated[float, typer.Option("--latency", help="added delay on every message published, ms")]
Jitter = Annotated[float, typer.Option("--jitter", help="uniform jitter around --latency, ms")]
Loss = Annotated[float, typer.Option("--loss", help="probability that a published message is dropped")]
Dup = Annotated[float, typer.Option("--dup", help="probability that a published message is sent twice")]
Reorder = Annotated[float, typer.Option("--reorder", help="probability that a message is held back past later ones")]
FaultKeys = Annotated[list[str] | None, typer.Option(
    "--fault-keys", help="key expressions the faults apply to (repeatable; default: all teammate traffic)")]
Mode = Annotated[str, typer.Option(
    "--mode", help="Zenoh mode: peer, client, router, or auto (client when only --connect is given, else peer)")]
TlsDir = Annotated[Path | None, typer.Option(
    "--tls", help="certificates directory made by `hrteam certs`: TLS links, only the team's members let in")]
Verbose = Annotated[bool, typer.Option("--verbose", "-v")]
Record = Annotated[list[str] | None, typer.Option(
    "--record", help="the run's recorder (rerun+http://HOST:PORT/proxy) to log into; repeat to add a viewer")]
RunId = Annotated[str | None, typer.Option("--run-id", help="the run's recording id, the same in every process")]


@dataclasses.dataclass(frozen=True)
class Network:
    """Where a process joins the bus: the first options of every process command."""

    listen: Listen = None
    connect: Connect = None
    team: Team = "team"
    mode: Mode = "auto"


@dataclasses.dataclass(frozen=True)
class Faults:
    """The faults to inject into what a process publishes, as every command that starts processes takes them."""

    latency: Latency = 0.0
    jitter: Jitter = 0.0
    loss: Loss = 0.0
    dup: Dup = 0.0
    reorder: Reorder = 0.0
    fault_keys: FaultKeys = None

    def plan(self, seed: int, scenario: FaultSpec | None = None) -> FaultPlan:
        return _faults(self.latency, self.jitter, self.loss, self.dup, self.reorder, self.fault_keys, seed, scenario)

    def args(self) -> list[str]:
        return fault_args(self.latency, self.jitter, self.loss, self.dup, self.reorder, self.fault_keys)


@dataclasses.dataclass(frozen=True)
class Member:
    """The last options of every process command: its logging, the faults it injects and its TLS identity."""

    verbose: Verbose = False
    faults: Faults = Faults()
    tls: TlsDir = None
    record: Record = None
    run_id: RunId = None

    def recording(self, who: str) -> Recording:
        """This process's part of the run's recording; off without both a recorder and a run id."""
        from bus.recording import Recording

        if bool(self.record) != bool(self.run_id):
            typer.echo("error: --record and --run-id go together", err=True)
            raise typer.Exit(2)
        return Recording(self.run_id, self.record or (), who)


NETWORK, MEMBER, FAULTS = Network(), Member(), Faults()  # the groups' defaults, as parameter defaults


def _is_group(kind: Any) -> bool:
    return isinstance(kind, type) and dataclasses.is_dataclass(kind)


def _options(group: type[Any]) -> list[inspect.Parameter]:
    """An option group's fields (a nested group's spread in place) as the command parameters typer reads."""
    params: list[inspect.Parameter] = []
    hints = get_type_hints(group, include_extras=True)
    for f in dataclasses.fields(group):
        kind = hints[f.name]
        if _is_group(kind):
            params += _options(kind)
        else:
            params.append(inspect.Parameter(f.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=f.default,
                                            annotation=kind))
    return params


def _gather(group: type[Any], values: dict[str, Any]) -> Any:
    """The option group ``group`` made of (and taken out of) the parsed ``values``."""
    hints = get_type_hints(group, include_extras=True)
    return group(**{f.name: _gather(hints[f.name], values) if _is_group(hints[f.name]) else values.pop(f.name)
                    for f in dataclasses.fields(group)})


def grouped(command: Callable[..., None]) -> Callable[..., None]:
    """``command`` with each parameter typed by an option group spread, where it stands, into the group's options:
    the help and the parsing see the options one by one, the command gets the group."""
    hints = get_type_hints(command, include_extras=True)
    groups = {name: kind for name, kind in hints.items() if _is_group(kind)}
    params: list[inspect.Parameter] = []
    for param in inspect.signature(command).parameters.values():
        kind = hints[param.name]
        params += _options(kind) if param.name in groups else [param.replace(annotation=kind)]

    @functools.wraps(command)
    def parsed(**values: Any) -> None:
        for name, group in groups.items():
            values[name] = _gather(group, values)
        command(**values)

    parsed.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]  # what typer reads
    parsed.__annotations__ = {param.name: param.annotation for param in params}
    return parsed


def command(function: Callable[..., None]) -> Callable[..., None]:
    """Register ``function`` as an ``hrteam`` command, its option groups spread (``grouped``)."""
    app.command()(grouped(function))
    return function


def _load(name: str | None) -> tuple[Scenario, Path]:
    path = resolve(name)
    try:
        return load_scenario(path), path
    except ScenarioError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def _check_metric(metric: str | None) -> None:
    if metric is not None and metric not in METRICS:
        typer.echo(f"error: --metric: expected one of {', '.join(METRICS)}, got {metric!r}", err=True)
        raise typer.Exit(2)


def _with_metric(sc: Scenario, metric: str | None) -> Scenario:
    if metric is None:
        return sc
    return sc.model_copy(update={"metric": sc.metric.model_copy(update={"mode": metric})})


def _logging(verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


# What teammates say to each other and to the world; the recorder's evaluation channels are left alone.
TEAM_TRAFFIC = tuple(f"hrteam/*/{k}/**" for k in ("peer", "world", "grasp", "camera", "dialog"))


def _faults(latency: float, jitter: float, loss: float, dup: float, reorder: float, keys: list[str] | None, seed: int,
            scenario: FaultSpec | None = None) -> FaultPlan:
    """The fault plan from the command line; the scenario's ``faults`` when the command line sets none."""
    from bus.faults import FaultPlan

    keys = list(keys or [])

    if scenario is not None and not any((latency, jitter, loss, dup, reorder, keys)):
        latency, jitter, loss, dup, reorder = (scenario.latency_ms, scenario.jitter_ms, scenario.loss, scenario.dup,
                                               scenario.reorder)
        keys = list(scenario.keys)

    for name, p in (("--loss", loss), ("--dup", dup), ("--reorder", reorder)):
        if not 0.0 <= p <= 1.0:
            typer.echo(f"error: {name}: a probability in [0, 1], got {p}", err=True)
            raise typer.Exit(2)
    if latency < 0 or jitter < 0:
        typer.echo("error: --latency and --jitter must be >= 0", err=True)
        raise typer.Exit(2)
    return FaultPlan(latency, jitter, loss, dup, reorder, tuple(keys) or TEAM_TRAFFIC, seed)


def fault_args(latency: float, jitter: float, loss: float, dup: float, reorder: float,
               keys: list[str] | None) -> list[str]:
    """The fault options again, for a child process's command line."""
    args = [f"--latency={latency}", f"--jitter={jitter}", f"--loss={loss}", f"--dup={dup}", f"--reorder={reorder}"]
    return args + [f"--fault-keys={k}" for k in keys or []]


def _tls(certs: Path | None, member: str, team: str) -> MemberTls | None:
    """This member's TLS identity from ``--tls DIR`` (None without it); exit 2 when the directory cannot serve it."""
    if certs is None:
        return None
    from bus.security import MemberTls

    try:
        return MemberTls.load(certs, member, team)
    except (OSError, KeyError, ValueError) as exc:
        typer.echo(f"error: --tls {certs}: {exc.args[0] if exc.args else exc}", err=True)
        raise typer.Exit(2) from None


def _roster(sc: Scenario):
    """Every process of this scenario's team, by the name it declares on the bus."""
    from bus.security import roster_of

    return roster_of(sc.name, [t.name for t in sc.teammates], [h.name for h in sc.humans])


def _bus(mode: str, listen: list[str] | None, connect: list[str] | None, faults: FaultPlan | None = None,
         tls: MemberTls | None = None) -> BusConfig:
    from bus.config import BusConfig
    from bus.faults import FaultPlan

    if mode == "auto":
        mode = "client" if connect and not listen else "peer"
    if mode not in ("peer", "client", "router"):
        typer.echo(f"error: --mode: expected auto, peer, client or router, got {mode!r}", err=True)
        raise typer.Exit(2)
    return BusConfig(mode=cast("BusMode", mode), listen=tuple(listen or ()), connect=tuple(connect or ()),
                     faults=faults or FaultPlan(), tls=tls)


def _serve(coro_factory) -> int:
    from bus.lifecycle import serve

    return serve(coro_factory)


@command
def validate(file: Annotated[str, typer.Argument(help="scenario file")]) -> None:
    """Check a scenario file; one line either way, exit 2 when it is malformed."""
    scenario, path = _load(file)
    typer.echo(f"{path}: ok ({scenario.name}: {len(scenario.behaviors())} behaviors, "
               f"{len(scenario.teammates)} teammates)")


def _render(node: TaskNode, prefix: str = "", last: bool = True, top: bool = True) -> list[str]:
    label = node.label if node.type == "PLACE" else f"{node.type} {node.label}"
    lines = [label if top else f"{prefix}{'└── ' if last else '├── '}{label}"]
    child_prefix = "" if top else prefix + ("    " if last else "│   ")
    for i, c in enumerate(node.children):
        lines += _render(c, child_prefix, i == len(node.children) - 1, False)
    return lines


@command
def tree(file: ScenarioArg = None) -> None:
    """Print a scenario's task tree."""
    scenario, _ = _load(file)
    typer.echo("\n".join(_render(scenario.task)))


@command
def scores(
    scenario: ScenarioArg = None,
    object_: Annotated[str | None, typer.Option(
        "--object", help="map where this object would score, over the whole table")] = None,
    step: Annotated[float, typer.Option(help="grid spacing of the map, m")] = 0.1,
    seed: Annotated[int, typer.Option(help="fixes the cameras' depth noise")] = 0,
) -> None:
    """Print what each robot's grasp module scores where SCENARIO's objects start, without starting a team."""
    from grasping.survey import Survey, format_map, format_scores, grid

    sc, _ = _load(scenario)
    if object_ is not None and object_ not in sc.objects:
        typer.echo(f"error: --object {object_!r}: not in {sc.name} (objects: {', '.join(sc.objects)})", err=True)
        raise typer.Exit(2)
    if not 0.02 <= step <= 1.0:
        typer.echo(f"error: --step {step}: must be within 0.02 and 1 m", err=True)
        raise typer.Exit(2)
    logging.basicConfig(level=logging.WARNING)
    with Survey(sc, seed=seed) as survey:
        if object_ is None:
            typer.echo(format_scores(sc, survey.scores()))
            return
        (x0, x1), (y0, y1) = survey.table_extent()
        xs, ys = grid(x0, x1, step), grid(y0, y1, step)
        typer.echo(format_map(sc, object_, xs, ys, survey.score_map(object_, xs, ys)))


@command
def certs(
    scenario: ScenarioArg = None,
    out: Annotated[Path | None, typer.Option(help="directory to write (default: certs/SCENARIO)")] = None,
    host: Annotated[list[str] | None, typer.Option(
        "--host", help="another host name or IP address the certificates are valid for (repeatable)")] = None,
) -> None:
    """Make a test CA and one certificate per member of SCENARIO's team (common name = the member's name), for
    `--tls DIR` on every process; a CA already in DIR is kept."""
    from bus.security import load_ca, make_team_certs

    sc, _ = _load(scenario)
    out_dir = out or Path("certs") / sc.name
    host = host or []
    if any(not h.strip() for h in host):
        typer.echo("error: --host: an empty host name", err=True)
        raise typer.Exit(2)
    roster = _roster(sc)
    kept = out_dir.is_dir() and load_ca(out_dir) is not None
    make_team_certs(out_dir, roster, tuple(host))
    typer.echo(f"{out_dir}: {'kept the CA in ca.pem' if kept else 'new test CA in ca.pem (key ca.key)'}; "
               f"certificate and key for {', '.join(roster.names())}")


@command
def run(
    scenario: ScenarioArg = None,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time; 1 is real time")] = 1.0,
    seed: Annotated[int, typer.Option(help="fixes object noise, human choices and injected faults")] = 0,
    out: Annotated[Path | None, typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="give up after this many wall-clock seconds")] = 900.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live progress")] = False,
    metric: MetricOpt = None,
    human: Annotated[
        list[str] | None,
        typer.Option("--human", help="NAME=interactive plays that person from this terminal, NAME=web from the "
                                     "dashboard (which it turns on) (repeatable)"),
    ] = None,
    faults: Faults = FAULTS,
    tls: TlsDir = None,
    port: Annotated[int | None, typer.Option(help="the team router's loopback port (default: a free one)")] = None,
    no_record: Annotated[bool, typer.Option("--no-record", help="write no OUT/recording.rrd")] = False,
    view: Annotated[bool, typer.Option(
        "--view", help="open a rerun viewer on the run as it starts (the web viewer, its address printed, where "
                       "there is no display)")] = False,
    dashboard: Annotated[bool, typer.Option(
        "--dashboard",
        help="serve the team's dashboard, live, at http://127.0.0.1:PORT/ (PORT: --dashboard-port)")] = False,
    dashboard_port: Annotated[int, typer.Option(
        "--dashboard-port", min=0, max=65535,
        help="the dashboard's loopback port (0: a free one; not --port, the team router's)")] = DASHBOARD_PORT,
) -> None:
    """Launch the world server and every teammate of SCENARIO on this machine and run the task to the end; every
    process logs into OUT/recording.rrd (hrteam view OUT replays it)."""
    from agents.team import RunOptions, run_team

    sc, path = _load(scenario)
    _check_metric(metric)
    interactive: list[str] = []
    web: list[str] = []
    for item in human or []:
        who, _, how = item.partition("=")
        if how not in ("interactive", "web") or who not in {h.name for h in sc.humans} or who in interactive + web:
            typer.echo(f"error: --human {item!r}: expected NAME=interactive or NAME=web, once each, with NAME one of "
                       f"{[h.name for h in sc.humans]}", err=True)
            raise typer.Exit(2)
        (interactive if how == "interactive" else web).append(who)
    if speed <= 0:
        typer.echo("error: --speed must be > 0", err=True)
        raise typer.Exit(2)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}"
    _logging()
    faults.plan(seed)
    launcher = _tls(tls, "launcher", team)
    if launcher is not None:
        missing = sorted(set(_roster(sc).names()) - set(launcher.roster.names()))
        if missing:
            typer.echo(f"error: --tls {tls}: no certificates for {missing}; run `hrteam certs {scenario or sc.name} "
                       f"--out {tls}`", err=True)
            raise typer.Exit(2)
    opts = RunOptions(speed=speed, seed=seed, team=team, timeout=timeout, quiet=quiet or bool(interactive),
                      metric=metric, interactive=tuple(interactive), fault_args=tuple(faults.args()), tls=tls,
                      port=port, record=not no_record, view=view,
                      dashboard_port=dashboard_port if dashboard or web else None, web=tuple(web))
    _interruptible()
    try:
        result = asyncio.run(run_team(sc, path, out_dir, opts))
    except KeyboardInterrupt:
        typer.echo(f"hrteam: interrupted; every process stopped; partial record in {out_dir}", err=True)
        raise typer.Exit(130) from None
    raise typer.Exit(result.exit_code)


@command
def dashboard(
    run_dir: Annotated[Path, typer.Argument(help="a finished run's folder (events.jsonl, summary.json)")],
    port: Annotated[int, typer.Option(min=0, max=65535, help="the page's loopback port (0: a free one)")]
    = DASHBOARD_PORT,
    scenario: Annotated[str | None, typer.Option(
        help="the run's scenario (default: RUN_DIR/scenario.yaml, else the shipped one summary.json names)")] = None,
) -> None:
    """Serve a finished run's dashboard from its files until Ctrl-C."""
    import json

    from agents.dashboard_web import finished

    if not (run_dir / "events.jsonl").is_file():
        typer.echo(f"error: {run_dir}: no events.jsonl (not a run's folder?)", err=True)
        raise typer.Exit(2)
    if scenario is None and (run_dir / "scenario.yaml").is_file():
        scenario = str(run_dir / "scenario.yaml")
    if scenario is None and (run_dir / "summary.json").is_file():
        scenario = json.loads((run_dir / "summary.json").read_text(encoding="utf-8")).get("scenario")
    sc, _ = _load(scenario)
    _logging()

    async def serve() -> None:
        try:
            served = await finished(run_dir, sc, port=port)
        except OSError as exc:
            typer.echo(f"error: the dashboard cannot listen on port {port}: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(f"hrteam: dashboard of {run_dir} at {served.url} (Ctrl-C to stop)")
        try:
            await served.task
        finally:
            await served.stop()

    _interruptible()
    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        raise typer.Exit(0) from None


@command
def compare(
    scenario: ScenarioArg = None,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time")] = 10.0,
    seed: Annotated[int, typer.Option()] = 0,
    out: Annotated[Path | None, typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="per run, wall-clock seconds")] = 900.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live progress")] = False,
    no_record: Annotated[bool, typer.Option("--no-record", help="write no recording.rrd for either run")] = False,
) -> None:
    """Run SCENARIO with --metric distance, then distance-and-grasp; print both allocations side by side. Each run
    writes its OUT/METRIC/recording.rrd."""
    from agents.compare import compare as run_compare
    from agents.team import RunOptions

    sc, path = _load(scenario)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}-compare"
    _logging()
    opts = RunOptions(speed=speed, seed=seed, team=team, timeout=timeout, quiet=quiet, record=not no_record)
    try:
        text, summaries = asyncio.run(run_compare(sc, path, out_dir, opts))
    except KeyboardInterrupt:
        typer.echo(f"hrteam: interrupted; every process stopped; partial record in {out_dir}", err=True)
        raise typer.Exit(130) from None
    typer.echo(text)
    typer.echo(f"timelines: {out_dir / 'compare.png'}")
    from grasping.survey import Survey, format_scores

    with Survey(sc, seed=seed) as survey:  # who could take each object, and why the others could not
        able = format_scores(sc, survey.scores())
    (out_dir / "abilities.txt").write_text(able + "\n", encoding="utf-8")
    typer.echo(f"\nwho can take each object where it starts (hrteam scores; {out_dir / 'abilities.txt'}):\n{able}")
    raise typer.Exit(0 if summaries["distance-and-grasp"]["success"] else 1)


@command
def view(
    run_dir: Annotated[Path, typer.Argument(help="a run's output folder (or its recording.rrd)")],
    web: Annotated[bool | None, typer.Option(
        "--web/--native", help="the web viewer or a window (default: a window where there is a display)")] = None,
    web_port: Annotated[int | None, typer.Option(help="the web viewer's port (default: a free one)")] = None,
) -> None:
    """Replay a recorded run in rerun's viewer until Ctrl-C (the web viewer prints its address)."""
    from agents.viewer import RECORDING_FILE, start_viewer

    path = run_dir / RECORDING_FILE if run_dir.is_dir() else run_dir
    if not path.is_file():
        typer.echo(f"error: {path}: no recording (was the run made with --no-record?)", err=True)
        raise typer.Exit(2)
    _interruptible()
    try:
        viewer = start_viewer(path, web=web, web_port=web_port)
    except RuntimeError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    try:
        typer.echo(f"hrteam: viewing {path} at {viewer.address}; Ctrl-C to end", err=False)
        viewer.proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    raise typer.Exit(0)


def _process(sc: Scenario, net: Network, member: Member, who: str, seed: int,
             process: Callable[[BusConfig, Recording], Awaitable[int]]) -> NoReturn:
    """Run one process of ``sc`` as ``who`` on the bus the options describe, logging into the run's recording
    when given one; exit with its exit code."""
    _logging(member.verbose)
    cfg = _bus(net.mode, net.listen, net.connect, member.faults.plan(seed, sc.faults), _tls(member.tls, who, net.team))
    rec = member.recording(who)
    raise typer.Exit(_serve(lambda: process(cfg, rec)))


def _one_of(name: str, names: list[str], error: str) -> None:
    if name not in names:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(2)


@command
def world(
    scenario: ScenarioArg = None,
    net: Network = NETWORK,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time")] = 1.0,
    seed: Annotated[int, typer.Option()] = 0,
    gui: Annotated[bool, typer.Option("--gui", help="open a pybullet window where there is a display")] = False,
    state_hz: Annotated[float, typer.Option(
        "--state-hz", help="world states per simulated second (and at least this many per wall-clock second)")] = 30.0,
    member: Member = MEMBER,
) -> None:
    """Run the pybullet world server alone."""
    from world import server

    sc, _ = _load(scenario)
    if state_hz <= 0:
        typer.echo(f"error: --state-hz: must be > 0, got {state_hz}", err=True)
        raise typer.Exit(2)
    _process(sc, net, member, "world", seed, lambda cfg, rec: server.run(
        sc, cfg, net.team, speed=speed, gui=gui, state_hz=state_hz, seed=seed, recording=rec))


@command
def robot(
    name: Annotated[str, typer.Argument(help="the teammate's name in the scenario")],
    scenario: ScenarioArg = None,
    net: Network = NETWORK,
    metric: MetricOpt = None,
    seed: Annotated[int, typer.Option(help="fixes the robot's observation noise")] = 0,
    member: Member = MEMBER,
) -> None:
    """Run one robot teammate alone."""
    from agents import robot as robot_process

    sc, _ = _load(scenario)
    _check_metric(metric)
    sc = _with_metric(sc, metric)
    robots = [t.name for t in sc.teammates]
    _one_of(name, robots, f"no teammate {name!r} in {sc.name} (have {robots})")
    _process(sc, net, member, name, seed, lambda cfg, rec: robot_process.run(
        sc, name, cfg, net.team, seed=seed, recording=rec))


@command
def human(
    name: Annotated[str, typer.Argument(help="the person's name in the scenario")],
    scenario: ScenarioArg = None,
    net: Network = NETWORK,
    seed: Annotated[int, typer.Option(help="fixes the person's choices, timing and answers")] = 0,
    interactive: Annotated[bool, typer.Option("--interactive", help="play this person from the terminal")] = False,
    web: Annotated[bool, typer.Option(
        "--web", help="play this person from the dashboard (`hrteam run --dashboard`): its clicks on the bus")] = False,
    robots_wait: Annotated[float | None, typer.Option(
        "--robots-wait", min=0.0,
        help="wall-clock seconds to wait for every robot to be ready before starting anyway "
             "(default: ROBOTS_WAIT_WALL_S in agents/human.py)")] = None,
    member: Member = MEMBER,
) -> None:
    """Run one human teammate alone: simulated by its policy, or played from the terminal."""
    from agents import human as human_process

    sc, _ = _load(scenario)
    people = [h.name for h in sc.humans]
    _one_of(name, people, f"no person {name!r} in {sc.name} (have {people})")
    if interactive and web:
        typer.echo("error: --interactive and --web: one or the other", err=True)
        raise typer.Exit(2)
    wait_s = human_process.ROBOTS_WAIT_WALL_S if robots_wait is None else robots_wait
    _process(sc, net, member, name, seed, lambda cfg, rec: human_process.run(
        sc, name, cfg, net.team, seed=seed, interactive=interactive, robots_wait=wait_s, recording=rec, web=web))


@command
def grasp(
    name: Annotated[str, typer.Argument(help="the robot whose camera this grasp module reads")],
    scenario: ScenarioArg = None,
    net: Network = NETWORK,
    seed: Annotated[int, typer.Option()] = 0,
    camera: Annotated[str, typer.Option(
        "--camera", help="sim: render the robot's head camera here from the world's states; bus: frames from "
                         "the bus (a real camera)")] = "sim",
    camera_hz: Annotated[float | None, typer.Option(
        "--camera-hz", min=0.0, max=30.0,
        help="the simulated camera's rate, frames per simulated second at most (default: the scenario's; 0: off)",
    )] = None,
    member: Member = MEMBER,
) -> None:
    """Run one robot's grasp module alone: camera frames in, per-object filtered grasp scores out."""
    from grasping import module

    sc, _ = _load(scenario)
    _one_of(name, [t.name for t in sc.teammates], f"no teammate {name!r} in {sc.name}")
    _one_of(camera, ["sim", "bus"], f"--camera: must be sim or bus, got {camera!r}")
    _process(sc, net, member, f"grasp-{name}", seed, lambda cfg, rec: module.run(
        sc, name, cfg, net.team, seed=seed, camera=camera, camera_hz=camera_hz, recording=rec))


def _interruptible() -> None:
    """Ctrl-C and SIGTERM both end a launch as KeyboardInterrupt (children stopped, partial record written), also
    when started in the background, where SIGINT comes ignored."""
    import signal

    def interrupt(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)


def _kills(items: list[str], sc: Scenario) -> tuple[tuple[str, float], ...]:
    names = [t.name for t in sc.teammates] + [h.name for h in sc.humans]
    out = []
    for item in items:
        who, _, at = item.partition("@")
        try:
            t = float(at)
        except ValueError:
            t = -1.0
        if who not in names or not t >= 0:
            typer.echo(f"error: --kill {item!r}: expected TEAMMATE@SECONDS with TEAMMATE one of {names}", err=True)
            raise typer.Exit(2)
        out.append((who, t))
    return tuple(out)


@command
def soak(
    scenario: ScenarioArg = None,
    runs: Annotated[int, typer.Option(help="episodes, back to back")] = 10,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time")] = 10.0,
    seed: Annotated[int, typer.Option(help="seed of the first episode; episode i runs with seed + i")] = 0,
    out: Annotated[Path | None, typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="per episode, wall-clock seconds; longer counts as a hang")] = 300.0,
    metric: MetricOpt = None,
    faults: Faults = FAULTS,
    kill: Annotated[list[str] | None, typer.Option("--kill", help="TEAMMATE@T: kill -9 that teammate T simulated "
                                                   "seconds after it first works on a behavior, every episode "
                                                   "(repeatable)")] = None,
    revive_after: Annotated[float | None, typer.Option(
        help="restart each killed teammate this many simulated seconds later (it rejoins mid-task)")] = None,
) -> None:
    """Run SCENARIO --runs times under injected faults, check every episode's invariants, print a report.
    Exit status 1 on any violation, hang or crash (a clean "task cannot complete" is reported, not fatal)."""
    from agents.soak import SoakReport
    from agents.soak import soak as run_soak
    from agents.team import RunOptions

    sc, path = _load(scenario)
    _check_metric(metric)
    if runs < 1 or speed <= 0 or (revive_after is not None and revive_after < 0):
        typer.echo("error: --runs must be >= 1, --speed > 0 and --revive-after >= 0", err=True)
        raise typer.Exit(2)
    faults.plan(seed)
    kills = _kills(kill or [], sc)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}-soak"
    _logging()
    said = (f"latency {faults.latency:g}±{faults.jitter:g} ms, loss {faults.loss:g}, dup {faults.dup:g}, "
            f"reorder {faults.reorder:g}"
            + (f", kill {', '.join(kill)}" if kill else "")
            + (f", restart after {revive_after:g} s" if kill and revive_after is not None else ""))
    opts = RunOptions(speed=speed, seed=seed, team=team, timeout=timeout, quiet=True, metric=metric, kill=kills,
                      revive_after=revive_after, fault_args=tuple(faults.args()))
    report = SoakReport(sc.name, said)
    _interruptible()
    try:
        asyncio.run(run_soak(sc, path, out_dir, runs, opts, report, say=typer.echo))
    except KeyboardInterrupt:
        typer.echo(f"hrteam: interrupted; every process stopped; the {len(report.episodes)} episodes that ended:",
                   err=True)
        typer.echo(report.text())
        raise typer.Exit(130) from None
    text = report.text()
    (out_dir / "soak.txt").write_text(text + "\n", encoding="utf-8")
    typer.echo(text)
    raise typer.Exit(0 if report.ok else 1)


@command
def record(
    scenario: ScenarioArg = None,
    connect: Connect = None,
    team: Team = "team",
    out: Annotated[Path | None, typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    tls: TlsDir = None,
    verbose: Verbose = False,
    rerun_port: Annotated[int | None, typer.Option(
        help="also host the run's rerun recorder on this port, for every host (OUT/recording.rrd); prints the "
             "--record and --run-id to give every process")] = None,
) -> None:
    """Record a team running on other hosts (events.jsonl, summary.json) until its robots have all left."""
    from agents.record import record as run_record

    sc, _ = _load(scenario)
    if not connect:
        typer.echo("error: --connect: the team's router endpoint is needed", err=True)
        raise typer.Exit(2)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}-record"
    _logging(verbose)
    cfg = _bus("client", [], connect, tls=_tls(tls, "launcher", team))
    raise typer.Exit(_serve(lambda: run_record(sc, cfg, team, out_dir, rerun_port=rerun_port)))


@command
def router(listen: Listen = None, team: Team = "team", tls: TlsDir = None) -> None:
    """Run a Zenoh router that teammates on several machines connect to."""
    from bus.session import Bus

    cfg = _bus("router", listen or ["tcp/0.0.0.0:7447"], [], tls=_tls(tls, "router", team))

    async def serve() -> int:
        bus = Bus(cfg, team).open()
        try:
            shown = cfg.tls.endpoints(list(cfg.listen)) if cfg.tls else list(cfg.listen)
            typer.echo(f"hrteam router listening on {', '.join(shown)}")
            await asyncio.Event().wait()
        finally:
            bus.close()
        return 0

    raise typer.Exit(_serve(serve))


if __name__ == "__main__":
    from bus.lifecycle import end_with_launcher

    end_with_launcher()
    app()
