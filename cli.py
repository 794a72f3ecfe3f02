"""The ``hrteam`` command: launch a team, run single processes, and check scenario files."""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from scenarios.schema import Scenario, ScenarioError, TaskNode, load_scenario, resolve

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Human and multi-robot teams on one shared task tree.")

ScenarioArg = Annotated[Optional[str], typer.Argument(help="scenario file, or the name of a shipped scenario")]
Listen = Annotated[list[str], typer.Option("--listen", help="Zenoh endpoint to listen on (repeatable)")]
Connect = Annotated[list[str], typer.Option("--connect", help="Zenoh endpoint to connect to (repeatable)")]
Team = Annotated[str, typer.Option("--team", help="team name; part of every key expression")]
MetricOpt = Annotated[
    Optional[str], typer.Option("--metric", help="distance or distance-and-grasp (default: the scenario's)")
]
METRICS = ("distance", "distance-and-grasp")
Latency = Annotated[float, typer.Option("--latency", help="added delay on every message published, ms")]
Jitter = Annotated[float, typer.Option("--jitter", help="uniform jitter around --latency, ms")]
Loss = Annotated[float, typer.Option("--loss", help="probability that a published message is dropped")]
Dup = Annotated[float, typer.Option("--dup", help="probability that a published message is sent twice")]
Reorder = Annotated[float, typer.Option("--reorder", help="probability that a message is held back past later ones")]
FaultKeys = Annotated[list[str], typer.Option(
    "--fault-keys", help="key expressions the faults apply to (repeatable; default: all teammate traffic)")]
Mode = Annotated[str, typer.Option("--mode", help="Zenoh mode: peer, client, router, or auto (client when only --connect is given, else peer)")]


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


def _faults(latency: float, jitter: float, loss: float, dup: float, reorder: float, keys: list[str], seed: int):
    from bus.faults import FaultPlan

    for name, p in (("--loss", loss), ("--dup", dup), ("--reorder", reorder)):
        if not 0.0 <= p <= 1.0:
            typer.echo(f"error: {name}: a probability in [0, 1], got {p}", err=True)
            raise typer.Exit(2)
    if latency < 0 or jitter < 0:
        typer.echo("error: --latency and --jitter must be >= 0", err=True)
        raise typer.Exit(2)
    return FaultPlan(latency, jitter, loss, dup, reorder, tuple(keys) or TEAM_TRAFFIC, seed)


def fault_args(latency: float, jitter: float, loss: float, dup: float, reorder: float, keys: list[str]) -> list[str]:
    """The fault options again, for a child process's command line."""
    args = [f"--latency={latency}", f"--jitter={jitter}", f"--loss={loss}", f"--dup={dup}", f"--reorder={reorder}"]
    return args + [f"--fault-keys={k}" for k in keys]


def _bus(mode: str, listen: list[str], connect: list[str], faults=None):
    from bus.config import BusConfig
    from bus.faults import FaultPlan

    if mode == "auto":
        mode = "client" if connect and not listen else "peer"
    if mode not in ("peer", "client", "router"):
        typer.echo(f"error: --mode: expected auto, peer, client or router, got {mode!r}", err=True)
        raise typer.Exit(2)
    return BusConfig(mode=mode, listen=tuple(listen), connect=tuple(connect), faults=faults or FaultPlan())  # type: ignore[arg-type]


def _serve(coro_factory) -> int:
    from bus.lifecycle import serve

    return serve(coro_factory)


@app.command()
def validate(file: Annotated[str, typer.Argument(help="scenario file")]) -> None:
    """Check a scenario file; one line either way, exit 2 when it is malformed."""
    scenario, path = _load(file)
    typer.echo(f"{path}: ok ({scenario.name}: {len(scenario.behaviors())} behaviors, {len(scenario.teammates)} teammates)")


def _render(node: TaskNode, prefix: str = "", last: bool = True, top: bool = True) -> list[str]:
    label = node.label if node.type == "PLACE" else f"{node.type} {node.label}"
    lines = [label if top else f"{prefix}{'└── ' if last else '├── '}{label}"]
    child_prefix = "" if top else prefix + ("    " if last else "│   ")
    for i, c in enumerate(node.children):
        lines += _render(c, child_prefix, i == len(node.children) - 1, False)
    return lines


@app.command()
def tree(file: ScenarioArg = None) -> None:
    """Print a scenario's task tree."""
    scenario, _ = _load(file)
    typer.echo("\n".join(_render(scenario.task)))


@app.command()
def run(
    scenario: ScenarioArg = None,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time; 1 is real time")] = 1.0,
    seed: Annotated[int, typer.Option(help="fixes object noise, human choices and injected faults")] = 0,
    out: Annotated[Optional[Path], typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="give up after this many wall-clock seconds")] = 900.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live progress")] = False,
    metric: MetricOpt = None,
    human: Annotated[
        list[str], typer.Option("--human", help="NAME=interactive plays that person from this terminal (repeatable)")
    ] = [],
    latency: Latency = 0.0,
    jitter: Jitter = 0.0,
    loss: Loss = 0.0,
    dup: Dup = 0.0,
    reorder: Reorder = 0.0,
    fault_keys: FaultKeys = [],
) -> None:
    """Launch the world server and every teammate of SCENARIO on this machine and run the task to the end."""
    from agents.team import RunOptions, run_team

    sc, path = _load(scenario)
    _check_metric(metric)
    interactive: list[str] = []
    for item in human:
        who, _, how = item.partition("=")
        if how != "interactive" or who not in {h.name for h in sc.humans}:
            typer.echo(f"error: --human {item!r}: expected NAME=interactive with NAME one of "
                       f"{[h.name for h in sc.humans]}", err=True)
            raise typer.Exit(2)
        interactive.append(who)
    if speed <= 0:
        typer.echo("error: --speed must be > 0", err=True)
        raise typer.Exit(2)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}"
    _logging()
    _faults(latency, jitter, loss, dup, reorder, fault_keys, seed)
    opts = RunOptions(speed=speed, seed=seed, team=team, timeout=timeout, quiet=quiet or bool(interactive), metric=metric,
                      interactive=tuple(interactive),
                      fault_args=tuple(fault_args(latency, jitter, loss, dup, reorder, fault_keys)))
    try:
        result = asyncio.run(run_team(sc, path, out_dir, opts))
    except KeyboardInterrupt:
        typer.echo(f"hrteam: interrupted; every process stopped; partial record in {out_dir}", err=True)
        raise typer.Exit(130) from None
    raise typer.Exit(result.exit_code)


@app.command()
def compare(
    scenario: ScenarioArg = None,
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time")] = 10.0,
    seed: Annotated[int, typer.Option()] = 0,
    out: Annotated[Optional[Path], typer.Option(help="output folder (default: a new folder under runs/)")] = None,
    team: Team = "team",
    timeout: Annotated[float, typer.Option(help="per run, wall-clock seconds")] = 900.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no live progress")] = False,
) -> None:
    """Run SCENARIO with --metric distance, then distance-and-grasp; print both allocations side by side."""
    from agents.compare import compare as run_compare
    from agents.team import RunOptions

    sc, path = _load(scenario)
    out_dir = out or Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{sc.name}-compare"
    _logging()
    opts = RunOptions(speed=speed, seed=seed, team=team, timeout=timeout, quiet=quiet)
    try:
        text, summaries = asyncio.run(run_compare(sc, path, out_dir, opts))
    except KeyboardInterrupt:
        typer.echo(f"hrteam: interrupted; every process stopped; partial record in {out_dir}", err=True)
        raise typer.Exit(130) from None
    typer.echo(text)
    typer.echo(f"timelines: {out_dir / 'compare.png'}")
    raise typer.Exit(0 if summaries["distance-and-grasp"]["success"] else 1)


@app.command()
def world(
    scenario: ScenarioArg = None,
    listen: Listen = [],
    connect: Connect = [],
    team: Team = "team",
    mode: Mode = "auto",
    speed: Annotated[float, typer.Option(help="simulated time per wall-clock time")] = 1.0,
    seed: Annotated[int, typer.Option()] = 0,
    gui: Annotated[bool, typer.Option("--gui", help="open a pybullet window where there is a display")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    latency: Latency = 0.0,
    jitter: Jitter = 0.0,
    loss: Loss = 0.0,
    dup: Dup = 0.0,
    reorder: Reorder = 0.0,
    fault_keys: FaultKeys = [],
) -> None:
    """Run the pybullet world server alone."""
    from world import server

    sc, _ = _load(scenario)
    _logging(verbose)
    cfg = _bus(mode, listen, connect, _faults(latency, jitter, loss, dup, reorder, fault_keys, seed))
    raise typer.Exit(_serve(lambda: server.run(sc, cfg, team, speed=speed, gui=gui, seed=seed)))


@app.command()
def robot(
    name: Annotated[str, typer.Argument(help="the teammate's name in the scenario")],
    scenario: ScenarioArg = None,
    listen: Listen = [],
    connect: Connect = [],
    team: Team = "team",
    mode: Mode = "auto",
    metric: MetricOpt = None,
    seed: Annotated[int, typer.Option(help="fixes the robot's observation noise")] = 0,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    latency: Latency = 0.0,
    jitter: Jitter = 0.0,
    loss: Loss = 0.0,
    dup: Dup = 0.0,
    reorder: Reorder = 0.0,
    fault_keys: FaultKeys = [],
) -> None:
    """Run one robot teammate alone."""
    from agents import robot as robot_process

    sc, _ = _load(scenario)
    _check_metric(metric)
    sc = _with_metric(sc, metric)
    if name not in {t.name for t in sc.teammates}:
        typer.echo(f"error: no teammate {name!r} in {sc.name} (have {[t.name for t in sc.teammates]})", err=True)
        raise typer.Exit(2)
    _logging(verbose)
    cfg = _bus(mode, listen, connect, _faults(latency, jitter, loss, dup, reorder, fault_keys, seed))
    raise typer.Exit(_serve(lambda: robot_process.run(sc, name, cfg, team, seed=seed)))


@app.command()
def human(
    name: Annotated[str, typer.Argument(help="the person's name in the scenario")],
    scenario: ScenarioArg = None,
    listen: Listen = [],
    connect: Connect = [],
    team: Team = "team",
    mode: Mode = "auto",
    seed: Annotated[int, typer.Option(help="fixes the person's choices, timing and answers")] = 0,
    interactive: Annotated[bool, typer.Option("--interactive", help="play this person from the terminal")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    latency: Latency = 0.0,
    jitter: Jitter = 0.0,
    loss: Loss = 0.0,
    dup: Dup = 0.0,
    reorder: Reorder = 0.0,
    fault_keys: FaultKeys = [],
) -> None:
    """Run one human teammate alone: simulated by its policy, or played from the terminal."""
    from agents import human as human_process

    sc, _ = _load(scenario)
    if name not in {h.name for h in sc.humans}:
        typer.echo(f"error: no person {name!r} in {sc.name} (have {[h.name for h in sc.humans]})", err=True)
        raise typer.Exit(2)
    _logging(verbose)
    cfg = _bus(mode, listen, connect, _faults(latency, jitter, loss, dup, reorder, fault_keys, seed))
    raise typer.Exit(_serve(lambda: human_process.run(sc, name, cfg, team, seed=seed, interactive=interactive)))


@app.command()
def grasp(
    name: Annotated[str, typer.Argument(help="the robot whose camera this grasp module reads")],
    scenario: ScenarioArg = None,
    listen: Listen = [],
    connect: Connect = [],
    team: Team = "team",
    mode: Mode = "auto",
    seed: Annotated[int, typer.Option()] = 0,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    latency: Latency = 0.0,
    jitter: Jitter = 0.0,
    loss: Loss = 0.0,
    dup: Dup = 0.0,
    reorder: Reorder = 0.0,
    fault_keys: FaultKeys = [],
) -> None:
    """Run one robot's grasp module alone: camera frames in, per-object filtered grasp scores out."""
    from grasping import module

    sc, _ = _load(scenario)
    if name not in {t.name for t in sc.teammates}:
        typer.echo(f"error: no teammate {name!r} in {sc.name}", err=True)
        raise typer.Exit(2)
    _logging(verbose)
    cfg = _bus(mode, listen, connect, _faults(latency, jitter, loss, dup, reorder, fault_keys, seed))
    raise typer.Exit(_serve(lambda: module.run(sc, name, cfg, team, seed=seed)))


@app.command()
def router(listen: Listen = [], team: Team = "team") -> None:
    """Run a Zenoh router that teammates on several machines connect to."""
    from bus.session import Bus

    cfg = _bus("router", listen or ["tcp/0.0.0.0:7447"], [])

    async def serve() -> int:
        bus = Bus(cfg, team).open()
        try:
            typer.echo(f"hrteam router listening on {', '.join(cfg.listen)}")
            await asyncio.Event().wait()
        finally:
            bus.close()
        return 0

    raise typer.Exit(_serve(serve))


if __name__ == "__main__":
    app()
