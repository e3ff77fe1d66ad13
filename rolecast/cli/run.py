"""`rolecast run`: one seeded run in bench mode, printed as a role trace or as JSON."""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from rolecast.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    LOSS_HELP,
    LOSS_KINDS_DEFAULT,
    LOSS_KINDS_HELP,
    TAU_HELP,
    Comm,
    check_loss_kinds,
    loss_kinds,
    number,
    print_trace,
)
from scenarios import ScenarioError, load_scenario

if TYPE_CHECKING:
    from rolecast.recording.recorder import Sinks

EXAMPLES = ("relay",)


def register(app: typer.Typer) -> None:
    """Add the run command to the root app."""
    app.command("run")(run)


def run(
    scenario: str = typer.Argument(..., help="A scenario file, or the example 'relay'."),
    seed: int = typer.Option(1, help="Root seed of the run."),
    loss: float = typer.Option(0.0, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    tau: float | None = typer.Option(None, callback=number("--tau", 0), help=TAU_HELP),
    robots: int = typer.Option(
        4, callback=number("--robots", 2, 64), help="Team size (relay only)."
    ),
    loss_until: float | None = typer.Option(
        None, callback=number("--loss-until", 0), help="Sim time at which faults stop."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    record: Path | None = typer.Option(None, help="Write a rerun recording (.rrd) here."),
    view: bool = typer.Option(False, "--view", help="Show the run in a spawned rerun viewer."),
    rerun_url: str | None = typer.Option(
        None, help="Stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy."
    ),
) -> None:
    """Run a team in bench mode (virtual time, in-memory bus, lossy links)."""
    from rolecast.recording.recorder import Sinks

    sinks = Sinks(record, view, rerun_url)
    if scenario in EXAMPLES:
        if sinks.any():
            typer.echo(f"error: {scenario}: recording needs a scenario file (a world)", err=True)
            raise typer.Exit(EXIT_BAD_INPUT)
        summary = _run_relay(seed, loss, loss_kinds(kinds), robots, loss_until)
    else:
        lossy = (loss, loss_kinds(kinds))
        summary = _run_scenario(Path(scenario), seed, lossy, comm, tau, sinks)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        print_trace(summary)
    if not summary["completed"] or summary["two_leaders"] or summary.get("dropped"):
        argv = ["rolecast", "run", scenario, "--seed", str(seed), "--loss", str(loss)]
        argv += [] if kinds == LOSS_KINDS_DEFAULT else ["--loss-kinds", kinds]
        if scenario in EXAMPLES:
            argv += ["--robots", str(robots)]
        argv += [] if comm is None else ["--comm", comm.value]
        argv += [] if tau is None else ["--tau", str(tau)]
        argv += [] if loss_until is None else ["--loss-until", str(loss_until)]
        typer.echo(f"run failed; reproduce with: {shlex.join(argv)}", err=True)
        raise typer.Exit(EXIT_FAILED)


def _run_relay(
    seed: int, loss: float, kinds: tuple[str, ...], robots: int, loss_until: float | None
) -> dict[str, Any]:
    from rolecast.sim.relay_run import RelayConfig
    from rolecast.sim.relay_run import run as run_relay

    cfg = RelayConfig(
        robots=robots, seed=seed, loss_p=loss, loss_kinds=kinds, loss_until_s=loss_until
    )
    return run_relay(cfg)[1]


def _run_scenario(
    path: Path,
    seed: int,
    lossy: tuple[float, tuple[str, ...]],
    comm: Comm | None,
    tau: float | None,
    sinks: Sinks,
) -> dict[str, Any]:
    from rolecast.recording.recorder import RecordingError, recording
    from rolecast.sim.world_run import RunOptions, run

    try:
        sc = load_scenario(path)
    except ScenarioError as exc:
        for problem in exc.problems:
            typer.echo(f"{exc.source}: {problem}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    loss, kinds = lossy
    opts = RunOptions(
        seed=seed,
        loss_p=loss,
        loss_kinds=kinds,
        comm=None if comm is None else comm.value,
        tau=tau,
    )
    try:
        with recording(sinks, sc) as recorder:
            summary = run(sc, opts, recorder=recorder).summary
    except (ValueError, RecordingError) as exc:
        typer.echo(f"error: {path}: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    if sinks.path is not None:
        typer.echo(f"recording: {sinks.path}", err=True)
    return summary
