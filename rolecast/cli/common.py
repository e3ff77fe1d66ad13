"""What the command modules share: exit codes, options' types, error and output helpers.

Command modules import this and nothing of each other.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

import typer

if TYPE_CHECKING:
    from scenarios import Scenario

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
SEED_HELP = "Seed for the scenario's random placements."
LOSS_HELP = "Message loss probability (of the --loss-kinds)."
LOSS_KINDS_HELP = "What --loss applies to: some of events,acks,states (paper: events,acks)."
LOSS_KINDS_DEFAULT = "events,acks"
TAU_HELP = "Reallocation threshold τ (search)."
RTF_HELP = "Real-time factor: sim seconds per wall s."
DURATION_HELP = "Sim seconds after which the run ends."
T = TypeVar("T")


class Comm(enum.StrEnum):
    """How robots exchange roles: by messages, or through the arm alone."""

    explicit = "explicit"
    implicit = "implicit"


def fail(message: str, code: int) -> NoReturn:
    """Print `error: message` on stderr and exit with code."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def number_problem(
    value: float, low: float | None = None, high: float | None = None, *, above: bool = False
) -> str | None:
    """Why `value` is not a finite number in [low, high] (``above``: > low), or None."""
    if not math.isfinite(value):
        return f"must be a finite number, not {value:g}"
    if low is not None and (value <= low if above else value < low):
        return f"must be {'>' if above else '>='} {low:g}, not {value:g}"
    if high is not None and value > high:
        return f"must be <= {high:g}, not {value:g}"
    return None


def check_numbers(
    option: str,
    values: Iterable[float],
    low: float | None = None,
    high: float | None = None,
    *,
    above: bool = False,
) -> None:
    """Exit 2 with one line naming `option` unless every value is finite and in range."""
    for value in values:
        problem = number_problem(value, low, high, above=above)
        if problem is not None:
            fail(f"{option}: {problem}", EXIT_BAD_INPUT)


N = TypeVar("N", int, float)


def number(
    option: str, low: float | None = None, high: float | None = None, *, above: bool = False
) -> Callable[[N | None], N | None]:
    """A typer callback for a numeric option: a finite number in [low, high] (``above``: the
    low end open), or one line naming the option and exit 2. Click's own ``min``/``max`` let
    ``nan`` through (every comparison with it is false), and ``inf`` as a maximum-less value."""

    def check(value: N | None) -> N | None:
        if value is not None:
            check_numbers(option, [value], low, high, above=above)
        return value

    return check


DURATION = number("--duration", 0, above=True)


def loss_kinds(text: str) -> tuple[str, ...]:
    """The message kinds of a --loss-kinds value, or one line naming the option and exit 2."""
    from netem.faults import parse_loss_kinds

    try:
        return parse_loss_kinds(text)
    except ValueError as exc:
        fail(f"--loss-kinds: {exc}", EXIT_BAD_INPUT)


def check_loss_kinds(text: str | None) -> str | None:
    """A typer callback for --loss-kinds: the value as given, once it parses (else exit 2)."""
    if text is not None:
        loss_kinds(text)
    return text


def load_or_exit(path: Path, seed: int, *, resolve: bool = True) -> Scenario:
    """The scenario resolved for `seed` (or as written, `resolve=False`), or exit 2 after
    printing each problem on its own line."""
    from scenarios import ScenarioError, load_scenario, resolve_scenario

    try:
        sc = load_scenario(path)
        return resolve_scenario(sc, seed, str(path)) if resolve else sc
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
