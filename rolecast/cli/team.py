"""Team mode's commands: `rolecast robot`, `world`, `router`, `team up` and `bench team`.

Each process is one command, so a team runs the same way launched by `rolecast team up` on
one machine, by docker compose, or by hand across hosts. Endpoints are explicit; a
``ZENOH_CONFIG`` json5 file overrides any Zenoh setting. Errors a user can cause (a bad
scenario, an unknown robot id, an endpoint in use) print one line and exit non-zero.
"""

from __future__ import annotations

import json
import logging
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from rolecast.cli.common import (
    DURATION,
    DURATION_HELP,
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    LOSS_HELP,
    LOSS_KINDS_DEFAULT,
    LOSS_KINDS_HELP,
    RTF_HELP,
    Comm,
    check_loss_kinds,
    fail,
    guard,
    loss_kinds,
    number,
    print_trace,
)

if TYPE_CHECKING:
    from rolecast.team.compose import Cut

app = typer.Typer(help="Run a team as separate processes.", no_args_is_help=True)

WORLD_LISTEN = "tcp/127.0.0.1:7448"  # where a hand-started world listens by default
ROUTER_LISTEN = "tcp/127.0.0.1:7447"  # Zenoh's usual port
LISTEN_HELP = "Endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7448."
CONNECT_HELP = "Endpoint to connect to (repeatable), e.g. tcp/HOST:7447."
MODE_HELP = "Zenoh mode: peer (default) or client (of a router)."
RECORD_HELP = "Write this process's part of the run's rerun recording (.rrd) here."
RECORDING_ID_HELP = "The run's recording id, the same in every process (default: from team, seed)."
CUT_HELP = (
    "Cut the link between robots A and B, both ways, over sim seconds [T0, T1): A-B@T0:T1 "
    "(repeatable; T1 may be inf)."
)


def register(root: typer.Typer) -> None:
    """Add robot, world, router and `team up` to the root app."""
    root.command("robot")(robot)
    root.command("world")(world)
    root.command("router")(router)
    root.add_typer(app, name="team")


def _ids(text: str | None, option: str) -> tuple[int, ...] | None:
    if not text:
        return None
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        fail(f"{option}: expected robot ids like 1,2,3, got {text!r}", EXIT_BAD_INPUT)
    return None


def _cuts(texts: list[str]) -> tuple[Cut, ...]:
    """The --cut options as cuts (exit 2, one line, on a malformed one)."""
    from rolecast.team.compose import parse_cut

    try:
        return tuple(parse_cut(text) for text in texts)
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)


def _settings(mode: str, listen: list[str], connect: list[str]) -> Any:
    from wire.zenoh_bus import ZenohConfigError, ZenohSettings, settings_from_env

    try:
        base = ZenohSettings(mode=mode, listen=tuple(listen), connect=tuple(connect))  # type: ignore[arg-type]
        return settings_from_env(base)
    except ZenohConfigError as exc:
        fail(str(exc), EXIT_BAD_INPUT)


def robot(
    scenario: Path = typer.Argument(..., help="The scenario file."),
    robot_id: int = typer.Option(..., "--id", help="This robot's id in the scenario."),
    connect: list[str] = typer.Option([WORLD_LISTEN], help=CONNECT_HELP),
    listen: list[str] = typer.Option(["tcp/127.0.0.1:0"], help=LISTEN_HELP),
    mode: str = typer.Option("peer", help=MODE_HELP),
    rtf: float | None = typer.Option(
        None,
        callback=number("--rtf", 0.01),
        help="The world's real-time factor (bounds sim times).",
    ),
    loss: float = typer.Option(0.0, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    seed: int = typer.Option(1, help="Root seed of the run (the same for every process)."),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    expect: str | None = typer.Option(None, help="Peers to wait for, e.g. 1,2 (default all)."),
    heartbeat_deadline: float | None = typer.Option(
        None,
        callback=number("--heartbeat-deadline", 0, above=True),
        help="Sim seconds without a peer's state before it is lost (default from loss).",
    ),
    probe: bool = typer.Option(False, help="Time robot-to-robot latency (stamps states)."),
    start_timeout: float = typer.Option(
        60.0,
        callback=number("--start-timeout", 0, above=True),
        help="Wall seconds to wait for the world.",
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress, not only faults."),
    record: Path | None = typer.Option(None, help=RECORD_HELP),
    recording_id: str | None = typer.Option(None, help=RECORDING_ID_HELP),
    cut: list[str] = typer.Option([], metavar="A-B@T0:T1", help=CUT_HELP),
) -> None:
    """Run one robot: its role engine, stepped on the world's observations, over Zenoh."""
    from agent.main import configure_logging
    from rolecast.tasks.base import RunOptions
    from rolecast.team import compose as team_compose
    from rolecast.team.launcher import die_with_parent

    die_with_parent()
    configure_logging(logging.INFO if verbose else logging.WARNING)
    cuts = _cuts(cut)
    settings = _settings(mode, [] if mode == "client" else listen, connect)
    exchange = comm.value if comm else None
    opts = RunOptions(seed=seed, loss_p=loss, loss_kinds=loss_kinds(kinds), comm=exchange)
    code = guard(
        lambda: team_compose.robot(
            scenario, robot_id, opts, settings, expect=_ids(expect, "--expect"),
            deadline_s=heartbeat_deadline, probe=probe, start_timeout_s=start_timeout,
            record=record, recording_id=recording_id, cuts=cuts, rtf=rtf,
        )
    )  # fmt: skip
    raise typer.Exit(code)


def world(
    scenario: Path = typer.Argument(..., help="The scenario file."),
    rtf: float = typer.Option(1.0, callback=number("--rtf", 0.01), help=RTF_HELP),
    listen: list[str] = typer.Option([WORLD_LISTEN], help=LISTEN_HELP),
    connect: list[str] = typer.Option([], help=CONNECT_HELP),
    mode: str = typer.Option("peer", help=MODE_HELP),
    loss: float = typer.Option(
        0.0, callback=number("--loss", 0, 1), help="The robots' loss (for the summary)."
    ),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    seed: int = typer.Option(1, help="Root seed of the run (the same for every process)."),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    robots: str | None = typer.Option(None, help="Robots to wait for, e.g. 1,2 (default all)."),
    duration: float | None = typer.Option(None, callback=DURATION, help=DURATION_HELP),
    summary: Path | None = typer.Option(None, help="Also write the JSON summary to this file."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
    quiet: bool = typer.Option(False, help="Print no summary (use with --summary)."),
    start_timeout: float = typer.Option(
        60.0,
        callback=number("--start-timeout", 0, above=True),
        help="Wall seconds to wait for the robots.",
    ),
    record: Path | None = typer.Option(None, help=RECORD_HELP),
    recording_id: str | None = typer.Option(None, help=RECORDING_ID_HELP),
) -> None:
    """Run the world: physics paced at rtf x wall clock; print the run's summary at the end."""
    from agent.main import configure_logging
    from rolecast.tasks.base import RunOptions
    from rolecast.team import compose as team_compose
    from rolecast.team.launcher import die_with_parent

    die_with_parent()
    configure_logging(logging.INFO)
    settings = _settings(mode, [] if mode == "client" else listen, connect)
    opts = RunOptions(
        seed=seed,
        loss_p=loss,
        loss_kinds=loss_kinds(kinds),
        comm=comm.value if comm else None,
        duration_s_max=duration,
    )
    wopts = team_compose.WorldRunOptions(
        rtf=rtf, robots=_ids(robots, "--robots"), start_timeout_s=start_timeout,
        record=record, recording_id=recording_id,
    )  # fmt: skip
    result = guard(lambda: team_compose.world(scenario, opts, wopts, settings))
    if summary is not None:
        team_compose.write_summary(result, summary)
    if not quiet:
        _print(result, as_json)
    if _failed(result):
        raise typer.Exit(EXIT_FAILED)


def router(
    listen: list[str] = typer.Option([ROUTER_LISTEN], help=LISTEN_HELP),
    connect: list[str] = typer.Option([], help="Other routers to mesh with."),
) -> None:
    """Run a Zenoh router (for teams across hosts) until SIGTERM or Ctrl-C."""
    import asyncio

    from rolecast.team.launcher import die_with_parent
    from rolecast.team.router import serve

    die_with_parent()
    guard(lambda: asyncio.run(serve(listen, connect)))


@app.command("up")
def team_up(
    scenario: Path = typer.Argument(..., help="The scenario file."),
    robots: int | None = typer.Option(
        None, callback=number("--robots", 1), help="Start only the first N robots."
    ),
    rtf: float = typer.Option(
        1.0, callback=number("--rtf", 0.01), help="Real-time factor of the world."
    ),
    loss: float = typer.Option(0.0, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    seed: int = typer.Option(1, help="Root seed of the run."),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    use_router: bool = typer.Option(False, "--router", help="Route through a Zenoh router."),
    duration: float | None = typer.Option(None, callback=DURATION, help=DURATION_HELP),
    timeout: float | None = typer.Option(
        None, callback=number("--timeout", 0, above=True), help="Wall seconds before giving up."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON object."),
    record: Path | None = typer.Option(
        None, help="Write one rerun recording (.rrd) of the run, merged from every process."
    ),
    robot_nice: int = typer.Option(
        10,
        callback=number("--robot-nice", 0, 19),
        help="Run robots this much below the world's CPU priority.",
    ),
    cut: list[str] = typer.Option([], metavar="A-B@T0:T1", help=CUT_HELP),
) -> None:
    """Start world and robots as separate processes, print the summary, tear them down."""
    from rolecast.team.compose import check_cuts, resolved
    from rolecast.team.launcher import TeamFailure, TeamOptions, run_team

    cuts = _cuts(cut)
    opts = TeamOptions(
        scenario, robots, rtf, loss, seed, use_router, comm.value if comm else None,
        duration, timeout, record=record, robot_nice=robot_nice, cuts=cuts,
        loss_kinds=loss_kinds(kinds),
    )  # fmt: skip
    sc = guard(lambda: resolved(scenario, seed))
    ids = sorted(r.id for r in sc.robots)
    guard(lambda: check_cuts(cuts, ids[:robots] if robots else ids, scenario))

    def say(line: str) -> None:
        typer.echo(f"team: {line}", err=True)

    try:
        summary = run_team(opts, ids, duration or sc.duration_s_max, say)
    except TeamFailure as exc:
        fail(str(exc), EXIT_FAILED)
    _print(summary, as_json)
    if _failed(summary):
        argv = ["rolecast", "team", "up", str(scenario), "--seed", str(seed), "--loss", str(loss)]
        argv += [] if kinds == LOSS_KINDS_DEFAULT else ["--loss-kinds", kinds]
        argv += ["--rtf", str(rtf)] + (["--robots", str(robots)] if robots else [])
        argv += [arg for c in cuts for arg in ("--cut", c.arg())]
        typer.echo(f"run failed; reproduce with: {shlex.join(argv)}", err=True)
        raise typer.Exit(EXIT_FAILED)


def _print(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        print_trace(summary)


def _failed(summary: dict[str, Any]) -> bool:
    return not summary["completed"] or bool(summary["two_leaders"]) or bool(summary["dropped"])
