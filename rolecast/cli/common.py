"""What the command modules share: exit codes, options' types, error and output helpers.

Command modules import this and nothing of each other.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

import typer

if TYPE_CHECKING:
    from scenarios import Scenario

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
SEED_HELP = "Seed for the scenario's random placements."
T = TypeVar("T")


class Comm(enum.StrEnum):
    """How robots exchange roles: by messages, or through the arm alone."""

    explicit = "explicit"
    implicit = "implicit"


def fail(message: str, code: int) -> NoReturn:
    """Print `error: message` on stderr and exit with code."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def load_or_exit(path: Path, seed: int) -> Scenario:
    """The resolved scenario, or exit 2 after printing each problem on its own line."""
    from scenarios import ScenarioError, load_scenario, resolve_scenario

    try:
        return resolve_scenario(load_scenario(path), seed, str(path))
    except ScenarioError as exc:
        for problem in exc.problems:
            typer.echo(f"{exc.source}: {problem}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None


def guard(work: Callable[[], T]) -> T:
    """Run work(), turning the errors a user can cause into one line and an exit code."""
    from rolecast.team.compose import TeamError
    from scenarios import ScenarioError
    from wire.zenoh_bus import ZenohConfigError, ZenohOpenError

    try:
        return work()
    except ScenarioError as exc:
        for problem in exc.problems:
            typer.echo(f"{exc.source}: {problem}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    except (TeamError, ZenohConfigError, ValueError) as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    except (ZenohOpenError, TimeoutError, RuntimeError) as exc:
        fail(str(exc) or type(exc).__name__, EXIT_FAILED)


def print_trace(summary: dict[str, Any]) -> None:
    """The role trace as a table, then the summary's figures on one line."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"{summary['task']} role trace (seed {summary['seed']})")
    for col in ("t [s]", "robot", "from", "to"):
        table.add_column(col)
    for t, robot, src, dst in summary["role_changes"]:
        table.add_row(f"{t:.2f}", str(robot), src, dst)
    console.print(table)
    keys = (
        "completed",
        "sim_time_s",
        "leader_changes",
        "two_leaders",
        "dropped",
        "messages_sent",
        "messages_lost",
        "retransmissions",
        "trace_hash",
    )
    console.print("  ".join(f"{k}={summary[k]}" for k in keys if k in summary))
