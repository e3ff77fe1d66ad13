"""The `rolecast` command line: the composition root's front door.

Heavy modules are imported inside the commands that need them, so `rolecast --help` stays fast
and a robot process never imports what it does not use.
"""

from __future__ import annotations

import typer

from rolecast.cli import (
    automaton,
    bench,
    chaos,
    plot,
    run,
    scenario,
    snapshot,
    sweep,
    team,
    view,
)

app = typer.Typer(
    name="rolecast",
    help="Coordinate robot teams by dynamic role assignment.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.add_typer(automaton.app, name="automaton")
app.add_typer(scenario.app, name="scenario")
app.add_typer(bench.app, name="bench")
app.add_typer(sweep.app, name="sweep")
app.add_typer(plot.app, name="plot")
run.register(app)
chaos.register(app)
team.register(app)
view.register(app)
snapshot.register(app)


def main() -> None:
    """Entry point of the `rolecast` console script."""
    from rolecast.extras import MissingExtra

    try:
        app()
    except MissingExtra as exc:  # an extra the command needs is not installed: one line
        typer.echo(f"error: {exc}", err=True)
        raise SystemExit(2) from None
