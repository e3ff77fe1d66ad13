"""Team mode's commands: `rolecast robot`, `world`, `router`, `team up` and `bench team`.

Each process is one command, so a team runs the same way launched by `rolecast team up` on
one machine, by docker compose, or by hand across hosts. Endpoints are explicit; a
``ZENOH_CONFIG`` json5 file overrides any Zenoh setting. Errors a user can cause (a bad
scenario, an unknown robot id, an endpoint in use) print one line and exit non-zero.
"""

from __future__ import annotations

import json
import logging
import os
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
RERUN_URL_HELP = "Stream to the rerun viewer at this URL, e.g. rerun+http://127.0.0.1:9876/proxy."
KEYS_HELP = (
    "A secured team's keys directory (rolecast team keys): TLS with mutual authentication on "
    "every link, and the team's access rules; tcp/ endpoints are taken as tls/."
)
KEYS_ENV = "ROLECAST_KEYS"
RERUN_URL_ENV = "ROLECAST_RERUN_URL"
AUTH_ENV = "ROLECAST_AUTH"
AUTH_HELP = (
    "With --keys: tls (certificates, encrypted links) or password (Zenoh's user and password: "
    "lighter, not encrypted; only through a router, every other process its client)."
)
OPEN_WARNING = (
    "warning: this team is open (unauthenticated): anyone who reaches its endpoints can "
    "publish on its keys; --keys DIR (or team up --secure) secures it"
)
CUT_HELP = (
    "Cut the link between robots A and B, both ways, over sim seconds [T0, T1): A-B@T0:T1 "
    "(repeatable; T1 may be inf)."
)


def register(root: typer.Typer) -> None:
    """Add robot, world, router and `team up` to the root app."""
    root.command("robot")(robot)
    root.command("world")(world)
    root.command("router")(router)
    root.command("compose")(compose)
    root.add_typer(app, name="team")


def keys_option() -> Any:
    """The --keys option of robot, world and router (also from $ROLECAST_KEYS)."""
    return typer.Option(None, "--keys", envvar=KEYS_ENV, help=KEYS_HELP)


def tls_file_option(name: str, what: str) -> Any:
    """One of --ca, --cert, --key (also from $ROLECAST_CA, ...): a file kept outside --keys."""
    return typer.Option(
        None,
        f"--{name}",
        envvar=f"ROLECAST_{name.upper()}",
        help=f"{what}, if not in the --keys directory (which then needs only team.json).",
    )


def _tls_files(ca: Path | None, cert: Path | None, key: Path | None) -> dict[str, Path]:
    return {name: p for name, p in (("ca", ca), ("cert", cert), ("key", key)) if p is not None}


def auth_option() -> Any:
    """The --auth option of robot, world, router and team up (also from $ROLECAST_AUTH)."""
    return typer.Option("tls", "--auth", envvar=AUTH_ENV, help=AUTH_HELP)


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


def _settings(
    mode: str,
    listen: list[str],
    connect: list[str],
    keys: Path | None = None,
    member: str = "",
    auth: str = "tls",
    files: dict[str, Path] | None = None,
) -> Any:
    """The process's Zenoh settings; with `keys`, `member`'s credentials (its TLS files from
    `files` where given; exit 2, one line, on a bad endpoint, keys directory or file).
    Without, one warning line that the team is open."""
    from wire.access import KeysError, load_credentials
    from wire.zenoh_bus import ZenohConfigError, ZenohSettings, secure_endpoints, settings_from_env

    try:
        base = ZenohSettings(mode=mode, listen=tuple(listen), connect=tuple(connect))  # type: ignore[arg-type]
        settings = settings_from_env(base)
        if keys is None:
            if files:
                raise KeysError(f"--{sorted(files)[0]}: needs --keys DIR (its team.json)")
            _warn_open()
            return settings
        if auth == "password" and mode == "peer":
            raise KeysError("--auth password: needs --mode client (only a router checks it)")
        return secure_endpoints(settings, load_credentials(keys, member, auth, files))
    except (ZenohConfigError, KeysError) as exc:
        fail(str(exc), EXIT_BAD_INPUT)


def _warn_open() -> None:
    """One line on an open team's process, unless `team up` (which says it once) started it."""
    from rolecast.team.launcher import PARENT_ENV

    if not os.environ.get(PARENT_ENV):
        typer.echo(OPEN_WARNING, err=True)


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
    rerun_url: str | None = typer.Option(None, envvar=RERUN_URL_ENV, help=RERUN_URL_HELP),
    cut: list[str] = typer.Option([], metavar="A-B@T0:T1", help=CUT_HELP),
    keys: Path | None = keys_option(),
    ca: Path | None = tls_file_option("ca", "The team CA's certificate"),
    cert: Path | None = tls_file_option("cert", "This member's certificate"),
    key: Path | None = tls_file_option("key", "This member's private key"),
    auth: str = auth_option(),
) -> None:
    """Run one robot: its role engine, stepped on the world's observations, over Zenoh."""
    from agent.main import configure_logging
    from rolecast.tasks.base import RunOptions
    from rolecast.team import compose as team_compose
    from rolecast.team.launcher import die_with_parent

    die_with_parent()
    configure_logging(logging.INFO if verbose else logging.WARNING)
    cuts = _cuts(cut)
    member = f"robot-{robot_id}"
    files = _tls_files(ca, cert, key)
    settings = _settings(
        mode, [] if mode == "client" else listen, connect, keys, member, auth, files
    )
    exchange = comm.value if comm else None
    opts = RunOptions(seed=seed, loss_p=loss, loss_kinds=loss_kinds(kinds), comm=exchange)
    code = guard(
        lambda: team_compose.robot(
            scenario, robot_id, opts, settings, expect=_ids(expect, "--expect"),
            deadline_s=heartbeat_deadline, probe=probe, start_timeout_s=start_timeout,
            record=record, recording_id=recording_id, cuts=cuts, rtf=rtf, rerun_url=rerun_url,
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
    rerun_url: str | None = typer.Option(None, envvar=RERUN_URL_ENV, help=RERUN_URL_HELP),
    keys: Path | None = keys_option(),
    ca: Path | None = tls_file_option("ca", "The team CA's certificate"),
    cert: Path | None = tls_file_option("cert", "This member's certificate"),
    key: Path | None = tls_file_option("key", "This member's private key"),
    auth: str = auth_option(),
) -> None:
    """Run the world: physics paced at rtf x wall clock; print the run's summary at the end."""
    from agent.main import configure_logging
    from rolecast.tasks.base import RunOptions
    from rolecast.team import compose as team_compose
    from rolecast.team.launcher import die_with_parent

    die_with_parent()
    configure_logging(logging.INFO)
    listen = [] if mode == "client" else listen
    settings = _settings(mode, listen, connect, keys, "world", auth, _tls_files(ca, cert, key))
    opts = RunOptions(
        seed=seed,
        loss_p=loss,
        loss_kinds=loss_kinds(kinds),
        comm=comm.value if comm else None,
        duration_s_max=duration,
    )
    wopts = team_compose.WorldRunOptions(
        rtf=rtf, robots=_ids(robots, "--robots"), start_timeout_s=start_timeout,
        record=record, recording_id=recording_id, rerun_url=rerun_url,
    )  # fmt: skip
    result = guard(lambda: team_compose.world(scenario, opts, wopts, settings))
    if summary is not None:
        team_compose.write_summary(result, summary)
    if not quiet:
        _print(result, as_json)
    if _failed(result):
        raise typer.Exit(EXIT_FAILED)


def compose(
    scenario: Path = typer.Argument(..., help="The scenario file."),
    out: Path | None = typer.Option(
        None, help="Write the compose file here (default: print it; with --up, a temporary file)."
    ),
    up: bool = typer.Option(False, "--up", help="Build, run the team to its end, take it down."),
    seed: int = typer.Option(1, help="With --up: the run's root seed."),
    loss: float = typer.Option(0.0, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str = typer.Option(
        LOSS_KINDS_DEFAULT, "--loss-kinds", callback=check_loss_kinds, help=LOSS_KINDS_HELP
    ),
    rtf: float = typer.Option(1.0, callback=number("--rtf", 0.01), help=RTF_HELP),
    base: str | None = typer.Option(
        None, help="With --up: build on this local base image (scripts/docker-base.sh)."
    ),
    project: str | None = typer.Option(None, help="With --up: the compose project name."),
) -> None:
    """Write the docker compose file of a scenario's team (a router, the world, one service
    per robot); with --up, run it: the world's summary comes last, its exit code is the run's."""
    import tempfile

    from rolecast.team import compose as team_compose
    from rolecast.team.compose_file import compose_text
    from rolecast.team.compose_run import ComposeError
    from rolecast.team.compose_run import up as compose_up

    root = Path(__file__).resolve().parents[2]
    if not (root / "Dockerfile").is_file():
        fail("compose needs the project's source tree (its Dockerfile); none next to it", 2)
    ids = guard(lambda: team_compose.team_ids(scenario, seed))
    # The image's build context as the file sees it (a temporary file of --up: absolute).
    where = out.resolve().parent if out is not None else root
    context = str(root) if up and out is None else os.path.relpath(root, where)
    made = shlex.join(["rolecast", "compose", str(scenario)])
    text = compose_text(scenario, ids, root, context=context, command=made)
    if not up:
        if out is None:
            typer.echo(text, nl=False)
        else:
            try:
                out.write_text(text, encoding="utf-8")
            except OSError as exc:
                fail(f"--out: cannot write {out}: {exc.strerror}", 2)
            typer.echo(f"compose: wrote {out} (robots {', '.join(map(str, ids))})")
        return
    env = {"SEED": str(seed), "LOSS": str(loss), "LOSS_KINDS": kinds, "RTF": str(rtf)}
    env.update({"BASE": base} if base else {})
    with tempfile.TemporaryDirectory(prefix="rolecast-compose-") as tmp:
        path = out if out is not None else Path(tmp) / "docker-compose.yml"
        path.write_text(text, encoding="utf-8")
        name = project or f"rolecast{os.getpid()}"
        try:
            code = compose_up(path, name, env, lambda line: typer.echo(line, err=True))
        except ComposeError as exc:
            fail(str(exc), 1)
    raise typer.Exit(code)


def router(
    listen: list[str] = typer.Option([ROUTER_LISTEN], help=LISTEN_HELP),
    connect: list[str] = typer.Option([], help="Other routers to mesh with."),
    keys: Path | None = keys_option(),
    ca: Path | None = tls_file_option("ca", "The team CA's certificate"),
    cert: Path | None = tls_file_option("cert", "This member's certificate"),
    key: Path | None = tls_file_option("key", "This member's private key"),
    auth: str = auth_option(),
) -> None:
    """Run a Zenoh router (for teams across hosts) until SIGTERM or Ctrl-C."""
    import asyncio

    from rolecast.team.launcher import die_with_parent
    from rolecast.team.router import serve

    die_with_parent()
    settings = _settings("router", listen, connect, keys, "router", auth, _tls_files(ca, cert, key))
    guard(lambda: asyncio.run(serve(settings)))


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
    rerun_url: str | None = typer.Option(
        None, help="Stream every process to the rerun viewer at this URL (live view)."
    ),
    robot_nice: int = typer.Option(
        10,
        callback=number("--robot-nice", 0, 19),
        help="Run robots this much below the world's CPU priority.",
    ),
    cut: list[str] = typer.Option([], metavar="A-B@T0:T1", help=CUT_HELP),
    secure: bool = typer.Option(
        False,
        help="Secure the team: keys made in a temporary directory (or --keys), mTLS, "
        "access control.",
    ),
    keys: Path | None = typer.Option(
        None, help="Secure the team with this keys directory (rolecast team keys)."
    ),
    auth: str = typer.Option("tls", help=AUTH_HELP),
) -> None:
    """Start world and robots as separate processes, print the summary, tear them down."""
    from rolecast.team.compose import check_cuts, resolved
    from rolecast.team.launcher import TeamFailure, TeamOptions, run_team

    cuts = _cuts(cut)
    opts = TeamOptions(
        scenario, robots, rtf, loss, seed, use_router, comm.value if comm else None,
        duration, timeout, record=record, rerun_url=rerun_url, robot_nice=robot_nice, cuts=cuts,
        secure=secure or keys is not None, keys=keys, auth=auth,
        loss_kinds=loss_kinds(kinds),
    )  # fmt: skip
    if auth not in ("tls", "password"):
        fail(f"--auth: {auth!r} is not one of tls, password", EXIT_BAD_INPUT)
    if auth == "password" and not (opts.secure and use_router):
        fail("--auth password: needs --secure (or --keys) and --router", EXIT_BAD_INPUT)
    sc = guard(lambda: resolved(scenario, seed))
    ids = sorted(r.id for r in sc.robots)
    guard(lambda: check_cuts(cuts, ids[:robots] if robots else ids, scenario))
    if keys is not None:
        _check_team_keys(keys, sc.team, ids, scenario, auth)

    def say(line: str) -> None:
        typer.echo(f"team: {line}", err=True)

    if not opts.secure:
        typer.echo(f"team: {OPEN_WARNING}", err=True)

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


def _check_team_keys(keys: Path, team: str, ids: list[int], scenario: Path, auth: str) -> None:
    """Exit 2 with one line unless `keys` holds every member's keys for the scenario's team."""
    from wire.access import ROUTER, WORLD, KeysError, check_team, load_credentials, robot_member

    try:
        for member in [*(robot_member(i) for i in ids), WORLD, ROUTER]:
            check_team(load_credentials(keys, member, auth), team, scenario)
    except KeysError as exc:
        fail(str(exc), EXIT_BAD_INPUT)


@app.command("keys")
def team_keys(
    scenario: Path = typer.Argument(..., help="The scenario file (its team and robots)."),
    out: Path = typer.Option(..., "--out", help="The directory to write the keys to."),
) -> None:
    """Make a secured team's keys: a CA, and a key and certificate per robot, world, router."""
    from rolecast.team.keys import KeysFailure, check_writable, make_keys

    team, ids = guard(lambda: _team_of(scenario))
    problem = check_writable(out)
    if problem is not None:
        fail(problem, EXIT_BAD_INPUT)
    try:
        names = make_keys(out, team, ids)
    except KeysFailure as exc:
        fail(str(exc), EXIT_FAILED)
    except OSError as exc:
        fail(f"--out: cannot write {out}: {exc.strerror or exc}", EXIT_BAD_INPUT)
    typer.echo(f"team {team!r}: a CA and keys for {', '.join(names)} in {out}")


def _team_of(scenario: Path) -> tuple[str, list[int]]:
    """The scenario's team and robot ids."""
    from rolecast.team.compose import resolved

    sc = resolved(scenario, 1)
    return sc.team, sorted(r.id for r in sc.robots)


def _print(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        print_trace(summary)


def _failed(summary: dict[str, Any]) -> bool:
    return not summary["completed"] or bool(summary["two_leaders"]) or bool(summary["dropped"])
