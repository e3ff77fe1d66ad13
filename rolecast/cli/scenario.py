"""`rolecast scenario check|show`: validate and print scenario files.

A bad file prints one line per problem to stderr, each naming the field
(``robots[2].arm.stiffness_npm: must be > 0``), and exits with code 2 — never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from rolecast.cli.common import SEED_HELP, load_or_exit

if TYPE_CHECKING:
    pass

app = typer.Typer(help="Validate and print scenario files.", no_args_is_help=True)


@app.command("check")
def check(
    file: Path = typer.Argument(..., help="Scenario file (TOML)."),
    seed: int = typer.Option(0, help=SEED_HELP),
) -> None:
    """Validate FILE; exit 2 listing every problem if it is bad."""
    sc = load_or_exit(file, seed)
    counts = f"{len(sc.robots)} robots, {len(sc.objects)} objects, {len(sc.obstacles)} obstacles"
    typer.echo(f"{file}: ok ({counts})")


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
