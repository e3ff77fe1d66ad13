"""`rolecast automaton list|show`: name and draw the registered role automata."""

from __future__ import annotations

import enum

import typer

from agent.automaton.draw import FORMATS

app = typer.Typer(help="List and draw the registered role automata.", no_args_is_help=True)


class Format(enum.StrEnum):
    """Diagram formats."""

    mermaid = "mermaid"
    dot = "dot"
    text = "text"


@app.command("list")
def list_automata() -> None:
    """Print the registered automata, one a line."""
    from rolecast.tasks.registry import automata

    for name in automata():
        typer.echo(name)


@app.command("show")
def show(
    name: str = typer.Argument(..., help="A name from `rolecast automaton list`."),
    fmt: Format = typer.Option(Format.mermaid, "--format", help="Diagram format."),
) -> None:
    """Draw one automaton."""
    from rolecast.tasks.registry import automata

    known = automata()
    if name not in known:
        typer.echo(f"error: unknown automaton {name!r}; known: {', '.join(known)}", err=True)
        raise typer.Exit(2)
    typer.echo(FORMATS[fmt.value](known[name].build()), nl=False)
