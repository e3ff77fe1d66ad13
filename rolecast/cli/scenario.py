"""`rolecast scenario check|show|generate`: validate, print and generate scenario files.

A bad file prints one line per problem to stderr, each naming the field
(``robots[2].arm.stiffness_npm: must be > 0``), and exits with code 2 — never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from rolecast.cli.common import EXIT_BAD_INPUT, SEED_HELP, fail, load_or_exit

if TYPE_CHECKING:
    from scenarios import Scenario

app = typer.Typer(help="Validate, print and generate scenario files.", no_args_is_help=True)


@app.command("check")
def check(
    file: Path = typer.Argument(..., help="Scenario file (TOML)."),
    seed: int = typer.Option(0, help=SEED_HELP),
) -> None:
    """Validate FILE; exit 2 listing every problem if it is bad."""
    sc = load_or_exit(file, seed)
    _check_task(file, sc)
    counts = f"{len(sc.robots)} robots, {len(sc.objects)} objects, {len(sc.obstacles)} obstacles"
    typer.echo(f"{file}: ok ({counts})")


def _check_task(file: Path, sc: Scenario) -> None:
    """Exit 2 with one line if the task's binding rejects the scenario (its ``task.params``)."""
    from rolecast.tasks.base import RunOptions
    from rolecast.tasks.registry import TASKS

    binding = TASKS.get(sc.task.kind) if sc.task is not None else None
    if binding is None:  # a scene for the world alone (kind "none", say): no task to check
        return
    try:
        binding.specs(sc, RunOptions())
    except ValueError as exc:
        typer.echo(f"{file}: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None


@app.command("show")
def show(
    file: Path = typer.Argument(..., help="Scenario file (TOML)."),
    seed: int = typer.Option(0, help=SEED_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of TOML."),
) -> None:
    """Print FILE resolved for SEED: defaults filled in, presets and placements written out."""
    from scenarios import dump_scenario

    sc = load_or_exit(file, seed)
    typer.echo(sc.model_dump_json(indent=2) if as_json else dump_scenario(sc), nl=as_json)


@app.command("generate")
def generate(
    family: str = typer.Argument(..., help="manipulation | search | patrol"),
    seed: int = typer.Option(1, help="Seed of the generated scenario."),
    robots: int | None = typer.Option(None, help="Team size instead of the drawn one."),
    out: Path | None = typer.Option(None, help="Write the file here instead of printing it."),
) -> None:
    """Print (or write) a scenario of FAMILY drawn from SEED, as `rolecast chaos` runs them."""
    from rolecast.chaos.generate import generate as draw
    from rolecast.chaos.generate import toml_text, write

    try:
        gen = draw(family, seed, robots)
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    if out is None:
        typer.echo(toml_text(gen), nl=False)
    else:
        typer.echo(f"{write(gen, out)}: {gen.notes[0]}")
