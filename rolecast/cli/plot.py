"""`rolecast plot timeline`: a run's velocities with its roles shaded (paper Fig. 8)."""

from __future__ import annotations

from pathlib import Path

import typer

from rolecast.cli.common import (
    LOSS_HELP,
    LOSS_KINDS_DEFAULT,
    LOSS_KINDS_HELP,
    Comm,
    check_loss_kinds,
    loss_kinds,
    number,
)
from rolecast.experiments.plots import timeline_plot
from scenarios import ScenarioError, load_scenario

app = typer.Typer(help="Figures of single runs.", no_args_is_help=True)


@app.command("timeline")
def timeline(
    scenario: Path = typer.Argument(..., help="Scenario file."),
    seed: int = typer.Option(1, help="Root seed of the run."),
    loss: float = typer.Option(0.0, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    out: Path = typer.Option(Path("out/timeline.png"), help="PNG to write."),
) -> None:
    """Run SCENARIO in bench mode and plot each robot's linear velocity and role over time."""
    from rolecast.sim.world_run import RunOptions, run

    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        for problem in exc.problems:
            typer.echo(f"{exc.source}: {problem}", err=True)
        raise typer.Exit(2) from None
    mode = None if comm is None else comm.value
    result = run(sc, RunOptions(seed=seed, loss_p=loss, loss_kinds=loss_kinds(kinds), comm=mode))
    s = result.summary
    lost = f"loss {loss:g}" + ("" if not loss or kinds == LOSS_KINDS_DEFAULT else f" ({kinds})")
    title = f"{scenario.stem}: {s['comm']}, {lost}, seed {seed}, {s['sim_time_s']:.1f} s"
    typer.echo(f"plot: {timeline_plot(result.velocities, out, title)}")
