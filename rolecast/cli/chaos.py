"""`rolecast chaos`: seeded fault-injection batches in bench mode (a simulation-testing
harness, after FoundationDB's simulator and TigerBeetle's VOPR), and the replay of one case.

A batch draws run i's scenario and faults from the root seed, runs it, checks the safety
invariants and liveness (`rolecast.chaos`), shrinks each failure, writes one CSV row per run
(resumable) and prints the figures, every failure with the command that reproduces it (and
its shrunk version), and the speed in runs per minute. Exit 1 if any run was unsafe (or, with
``--strict``, failed liveness), 2 on bad arguments.

``--team`` runs the manipulation and patrol families as real process teams instead
(`rolecast.chaos.team`: a world and a process per robot over Zenoh on 127.0.0.1, at ``--rtf``),
one team at a time, with a robot paused (SIGSTOP/SIGCONT), a robot killed (SIGKILL) and a link
cut between two robots, drawn from the root seed; a rich table and a CSV (``team-runs.csv``,
resumable), every failure with its replay (``rolecast chaos --team --replay S:I``), each run's
log under ``team-logs/``. Not shrunk; exit 1 also if a team could not run or end (``error``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from rolecast.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, fail, number
from rolecast.tasks.manipulation import HANDOVERS

if TYPE_CHECKING:
    from collections.abc import Iterator

    from rolecast.chaos.batch import Job
    from rolecast.experiments.sweep import LocalPool

FAMILY_CHOICES = ("manipulation", "search", "patrol", "all")


def register(app: typer.Typer) -> None:
    """Add the chaos command to the root app."""
    app.command("chaos")(chaos)


def chaos(
    runs: int | None = typer.Option(None, help="Runs in the batch (default 100)."),
    minutes: float | None = typer.Option(
        None, callback=number("--minutes", 0, above=True), help="Run batches for this long instead."
    ),
    seed: int = typer.Option(1, help="Root seed: run i's scenario and faults derive from it."),
    jobs: int = typer.Option(0, help="Worker processes (0: one per core)."),
    family: str = typer.Option("all", help="manipulation | search | patrol | all (in turn)."),
    out: Path = typer.Option(
        Path("out/chaos"), help="Directory of the CSV (runs.csv; --team: team-runs.csv, logs)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    strict: bool = typer.Option(False, help="Exit 1 on liveness failures too."),
    loss_max: float = typer.Option(0.3, help="Cap of each message kind's long-run loss."),
    shrink: bool | None = typer.Option(
        None, "--shrink/--no-shrink", help="Shrink failures (batch: on; replay: off)."
    ),
    floor: bool = typer.Option(False, help="Then time the same runs without faults."),
    replay: str | None = typer.Option(None, metavar="SEED:INDEX", help="Run one case again."),
    drop: str = typer.Option("", help="Replay: faults to leave out (a,b,...; 'all')."),
    robots: int | None = typer.Option(None, help="Replay: the team size."),
    team: bool = typer.Option(
        False, "--team", help="Real process teams (manipulation, patrol); default 10 runs."
    ),
    rtf: float | None = typer.Option(None, help="--team: the world's real-time factor (6)."),
    handover: str = typer.Option(
        "", help="Manipulation's hand-over in every run: confirm | pass (default: as generated)."
    ),
    pause_max: float = typer.Option(
        6.0,
        callback=number("--pause-max", 0.3, 600.0, above=True),
        help="Longest pause of a robot, sim s (team mode's reach: 36).",
    ),
) -> None:
    """Fault-injection batches: safety under chaos, liveness once the faults heal."""
    if handover not in ("", *HANDOVERS):
        fail(f"--handover: must be one of {', '.join(HANDOVERS)}, not {handover!r}", EXIT_BAD_INPUT)
    if team:
        if handover:
            fail("--handover: bench mode only, not with --team", EXIT_BAD_INPUT)
        _team_only_checks(minutes, jobs, floor, bool(shrink), loss_max, pause_max)
        _team(runs, seed, family, out, as_json, strict, replay, drop, robots, rtf)
        return
    if rtf is not None:
        fail("--rtf goes with --team", EXIT_BAD_INPUT)
    names = _common_checks(family, loss_max, drop)
    if replay is not None:
        case = (names, robots, loss_max, handover, pause_max)
        _replay(replay, family, case, bool(shrink), as_json, strict)
        return
    _batch_checks(runs, minutes, jobs, bool(names) or robots is not None)
    kw = {
        "loss_max": loss_max,
        "shrink": shrink is not False,
        "handover": handover,
        "pause_max": pause_max,
    }
    rows, stats = _batch(seed, family, runs, minutes, jobs, out, kw)
    if floor:
        stats["floor"] = _floor(rows, jobs, loss_max, handover)
    from rolecast.chaos import render

    (render.print_json if as_json else render.print_report)(rows, stats)
    unsafe = any(r["status"] == "unsafe" for r in rows)
    if unsafe or (strict and any(r["status"] == "liveness" for r in rows)):
        raise typer.Exit(EXIT_FAILED)


def _common_checks(family: str, loss_max: float, drop: str) -> tuple[str, ...]:
    """Exit 2 on a bad family, loss cap or fault name; the faults to drop."""
    from rolecast.chaos.faults import check_atoms

    if family not in FAMILY_CHOICES:
        fail(
            f"--family: must be one of {', '.join(FAMILY_CHOICES)}, not {family!r}", EXIT_BAD_INPUT
        )
    if not 0.0 <= loss_max < 1.0:
        fail(f"--loss-max: must be in [0, 1), not {loss_max:g}", EXIT_BAD_INPUT)
    names = tuple(d.strip() for d in drop.split(",") if d.strip())
    try:
        check_atoms(list(names))
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    return names


def _batch_checks(runs: int | None, minutes: float | None, jobs: int, replay_only: bool) -> None:
    """Exit 2 on options a batch does not take or on bad sizes."""
    if replay_only:
        fail("--drop and --robots go with --replay", EXIT_BAD_INPUT)
    if runs is not None and minutes is not None:
        fail("give --runs or --minutes, not both", EXIT_BAD_INPUT)
    if (runs is not None and runs < 1) or (minutes is not None and minutes <= 0):
        fail("--runs must be >= 1 and --minutes > 0", EXIT_BAD_INPUT)
    if jobs < 0:
        fail("--jobs must be >= 0", EXIT_BAD_INPUT)


def _executor(jobs: int) -> LocalPool:
    from rolecast.experiments.sweep import LocalPool

    return LocalPool(jobs or (os.cpu_count() or 1))


def _chunks(
    seed: int, family: str, runs: int | None, minutes: float | None, width: int, **kw: Any
) -> Iterator[list[Job]]:
    """The batch's jobs: all at once for --runs; for --minutes, `width` at a time until then."""
    from rolecast.chaos.batch import jobs_for

    if minutes is None:
        yield jobs_for(seed, family, range(runs or 100), **kw)
        return
    deadline_s, start = time.perf_counter() + 60.0 * minutes, 0
    while time.perf_counter() < deadline_s:
        yield jobs_for(seed, family, range(start, start + width), **kw)
        start += width


def _batch(
    seed: int,
    family: str,
    runs: int | None,
    minutes: float | None,
    jobs: int,
    out: Path,
    kw: dict[str, Any],
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run the batch (resuming out/runs.csv); the rows of its runs and the speed figures
    (kw: each job's loss_max, shrink, handover and pause_max)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from rolecast.chaos.batch import KEY_FIELDS, run_batch, todo
    from rolecast.experiments.sweep import read_rows

    csv_path, executor = out / "runs.csv", _executor(jobs)
    started, asked = time.perf_counter(), set()
    rows_new: list[dict[str, Any]] = []
    columns = (BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task("chaos", total=None if minutes else (runs or 100))
        chunks = _chunks(seed, family, runs, minutes, 8 * executor.jobs, **kw)
        for chunk in chunks:
            asked |= {job.key() for job in chunk}
            bar.advance(task, len(chunk) - len(todo(chunk, csv_path)))
            rows_new += run_batch(chunk, csv_path, executor, lambda row: bar.advance(task))
    rows = [r for r in read_rows(csv_path) if tuple(r.get(k, "") for k in KEY_FIELDS) in asked]
    stats = {
        "seed": seed,
        "family": family,
        "csv": str(csv_path),
        "new_runs": len(rows_new),
        "wall_s": round(time.perf_counter() - started, 2),
        "jobs": executor.jobs,
        "shrink_s": round(sum(float(r.get("shrink_wall_s") or 0.0) for r in rows_new), 1),
    }
    return sorted(rows, key=lambda r: int(r["index"])), stats


def _floor(rows: list[dict[str, Any]], jobs: int, loss_max: float, handover: str) -> dict[str, Any]:
    """Time the batch's runs again without any fault and without shrinking (not written)."""
    from rolecast.chaos.batch import Job, run_job
    from rolecast.chaos.case import Case

    cases = [
        Job(
            Case(int(r["seed"]), int(r["index"]), r["family"], ("all",), None, loss_max, handover),
            False,
        )
        for r in rows
    ]
    started = time.perf_counter()
    for _ in _executor(jobs).map_unordered(run_job, cases):
        pass
    return {"runs": len(cases), "wall_s": round(time.perf_counter() - started, 2)}


def _parse_case(text: str) -> tuple[int, int]:
    root, sep, index = text.partition(":")
    try:
        if sep and int(index) >= 0:
            return int(root), int(index)
    except ValueError:
        pass
    fail(f"--replay: expected SEED:INDEX (two integers, INDEX >= 0), not {text!r}", EXIT_BAD_INPUT)


def _replay(
    text: str,
    family: str,
    given: tuple[tuple[str, ...], int | None, float, str, float],
    shrink: bool,
    as_json: bool,
    strict: bool,
) -> None:
    """Run one case again (and shrink it if asked); exit 1 if it is unsafe (given: the faults
    to drop, the team size, the loss cap, the hand-over and the pause cap)."""
    from rolecast.chaos import render
    from rolecast.chaos.batch import family_of, row_of, status
    from rolecast.chaos.case import Case, run_case
    from rolecast.chaos.shrink import shrink as shrink_case

    root, index = _parse_case(text)
    drop, robots, loss_max, handover, pause_max = given
    case = Case(root, index, family_of(family, index), drop, robots, loss_max, handover, pause_max)
    try:
        outcome = run_case(case)
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    verdict = status(outcome)
    shrunk = shrink_case(outcome) if shrink and verdict in ("unsafe", "liveness") else None
    row = row_of(outcome, verdict, shrunk, 0.0)
    (render.print_case_json if as_json else render.print_case)(outcome, row)
    if verdict == "unsafe" or (strict and verdict == "liveness"):
        raise typer.Exit(EXIT_FAILED)


# -- team mode ----------------------------------------------------------------------------------


def _team_only_checks(
    minutes: float | None, jobs: int, floor: bool, shrink: bool, loss_max: float, pause_max: float
) -> None:
    """Exit 2 on bench-mode options given with --team."""
    given = [
        name
        for name, on in (
            ("--minutes", minutes is not None),
            ("--jobs", jobs != 0),
            ("--floor", floor),
            ("--shrink", shrink),
            ("--loss-max", loss_max != 0.3),
            ("--pause-max", pause_max != 6.0),
        )
        if on
    ]
    if given:
        fail(f"{', '.join(given)}: bench mode only, not with --team", EXIT_BAD_INPUT)


def _team(
    runs: int | None,
    seed: int,
    family: str,
    out: Path,
    as_json: bool,
    strict: bool,
    replay: str | None,
    drop: str,
    robots: int | None,
    rtf: float | None,
) -> None:
    """`rolecast chaos --team`: a batch of real teams, or one case again."""
    from rolecast.chaos import team_faults
    from rolecast.chaos.team import FAMILIES, RTF

    if family not in (*FAMILIES, "all"):
        fail(f"--family: --team runs {', '.join(FAMILIES)} or all, not {family!r}", EXIT_BAD_INPUT)
    if rtf is not None and not 0.0 < rtf <= 50.0:
        fail(f"--rtf: must be in (0, 50], not {rtf:g}", EXIT_BAD_INPUT)
    names = tuple(d.strip() for d in drop.split(",") if d.strip())
    try:
        team_faults.check_atoms(list(names))
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    if replay is None and (names or robots is not None):
        fail("--drop and --robots go with --replay", EXIT_BAD_INPUT)
    if runs is not None and runs < 1:
        fail("--runs must be >= 1", EXIT_BAD_INPUT)
    if replay is not None:
        _team_replay(replay, family, names, robots, rtf or RTF, out, as_json, strict)
    else:
        _team_batch(seed, family, runs or 10, rtf or RTF, out, as_json, strict)


def _team_batch(
    seed: int, family: str, runs: int, rtf: float, out: Path, as_json: bool, strict: bool
) -> None:
    """Run the team batch (resuming out/team-runs.csv), print it; exit 1 on a failure."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    from rolecast.chaos import render
    from rolecast.chaos.batch import todo
    from rolecast.chaos.team_batch import KEY_FIELDS, TeamJob, jobs_for, run_team_batch
    from rolecast.experiments.sweep import read_rows
    from rolecast.team.launcher import signals_end_the_run

    csv_path, logs = out / "team-runs.csv", out / "team-logs"
    jobs = jobs_for(seed, family, range(runs), rtf)
    started = time.perf_counter()
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with signals_end_the_run(), Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task("team chaos", total=runs)
        bar.advance(task, runs - len(todo(jobs, csv_path, KEY_FIELDS)))

        def progress(job: TeamJob, text: str) -> None:
            c = job.case
            bar.update(task, description=f"{c.family} #{c.index}: {text}")

        def on_row(row: dict[str, Any]) -> None:
            bar.advance(task)
            what = row["safety"] or row["error"] or row["end_reason"]
            line = f"#{row['index']} {row['family']}: {row['status']} ({what}), "
            bar.console.print(line + f"{row['wall_s']:.0f} s", highlight=False)

        rows_new = run_team_batch(jobs, csv_path, on_row, logs=logs, progress=progress)
    asked = {job.key() for job in jobs}
    rows = [r for r in read_rows(csv_path) if tuple(r.get(k, "") for k in KEY_FIELDS) in asked]
    rows.sort(key=lambda r: int(r["index"]))
    stats = {
        "mode": "team",
        "rtf": rtf,
        "seed": seed,
        "family": family,
        "csv": str(csv_path),
        "logs": str(logs),
        "new_runs": len(rows_new),
        "wall_s": round(time.perf_counter() - started, 2),
        "jobs": 1,
    }
    (render.print_json if as_json else render.print_report)(rows, stats)
    bad = {"unsafe", "error", *(("liveness",) if strict else ())}
    if any(r["status"] in bad for r in rows):
        raise typer.Exit(EXIT_FAILED)


def _team_replay(
    text: str,
    family: str,
    drop: tuple[str, ...],
    robots: int | None,
    rtf: float,
    out: Path,
    as_json: bool,
    strict: bool,
) -> None:
    """Run one team case again; exit 1 if it is unsafe or could not run."""
    from rolecast.chaos import render
    from rolecast.chaos.team import TeamCase, draw, family_of, run_case
    from rolecast.chaos.team_batch import row_of, verdict
    from rolecast.team.launcher import signals_end_the_run

    root, index = _parse_case(text)
    case = TeamCase(root, index, family_of(family, index), drop, robots, rtf)
    try:
        draw(case)  # a team size the family does not have, say
    except ValueError as exc:
        fail(str(exc), EXIT_BAD_INPUT)
    with signals_end_the_run():
        outcome = run_case(case, logs=out / "team-logs")
    row = row_of(outcome)
    (render.print_team_case_json if as_json else render.print_team_case)(outcome, row)
    status = verdict(outcome)
    if status in ("unsafe", "error") or (strict and status == "liveness"):
        raise typer.Exit(EXIT_FAILED)
