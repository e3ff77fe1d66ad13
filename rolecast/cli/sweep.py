"""`rolecast sweep loss|tau`: many seeded runs, a CSV of one row per run, and the plots."""

from __future__ import annotations

import os
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn
from rich.table import Table

from netem.faults import loss_kinds_text
from rolecast.cli.common import (
    EXIT_BAD_INPUT,
    LOSS_KINDS_DEFAULT,
    check_numbers,
    fail,
    loss_kinds,
    number,
)
from rolecast.experiments.plots import SERIES_COLORS, interval_plot, mean_ci95, series_plot
from rolecast.experiments.sweep import (
    DaskExecutor,
    Executor,
    Job,
    LocalPool,
    parse_range,
    run_sweep,
)
from rolecast.experiments.tau_rows import (
    DETECTORS,
    UNKNOWN,
    completion_times,
    deadlocks_by_detector,
    deadlocks_by_kind,
    deadlocks_per_100,
    kinds_present,
    runs_per_tau,
)
from rolecast.tasks.manipulation import HANDOVERS
from rolecast.tasks.search_deadlock import KINDS
from scenarios import ScenarioError, load_scenario

__all__ = ["app", "deadlocks_by_detector", "deadlocks_per_100"]

app = typer.Typer(help="Seeded sweeps over loss rate or τ, with plots.", no_args_is_help=True)


def _executor(jobs: int, scheduler: str | None) -> Executor:
    """A Dask cluster's (--scheduler) or a local pool; a scheduler that cannot be reached, or
    Dask not installed, is one line and exit 2."""
    if scheduler:
        try:
            return DaskExecutor(scheduler)
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
    return LocalPool(jobs or (os.cpu_count() or 1))


def _check(
    path: Path, option: str, values: str, low: float, high: float | None = None
) -> list[float]:
    """The values of a START:STOP:STEP or a,b,c option, each in [low, high]; exit 2 (one line
    naming the option) on a bad one or a bad scenario."""
    try:
        load_scenario(path)
        parsed = parse_range(values)
    except ScenarioError as exc:
        for problem in exc.problems:
            typer.echo(f"{exc.source}: {problem}", err=True)
    except ValueError as exc:
        fail(f"{option}: {exc}", EXIT_BAD_INPUT)
    else:
        check_numbers(option, parsed, low, high)
        return parsed
    raise typer.Exit(EXIT_BAD_INPUT)


def _run(jobs: list[Job], out: Path, executor: Executor) -> list[dict[str, str]]:
    csv_path = out / "runs.csv"
    started = time.perf_counter()
    columns = (BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*Progress.get_default_columns()[:1], *columns, transient=False) as bar:
        from rolecast.experiments.sweep import pending

        task = bar.add_task("runs", total=len(jobs), completed=len(jobs) - pending(jobs, csv_path))
        rows = run_sweep(jobs, csv_path, executor, lambda row: bar.advance(task))
    Console(stderr=True).print(
        f"{len(rows)} rows in {csv_path} ({time.perf_counter() - started:.1f} s this time)"
    )
    return rows


@app.command("loss")
def loss(
    scenario: Path = typer.Argument(..., help="Scenario file (manipulation)."),
    rates: str = typer.Option("0:0.9:0.1", help="Loss rates START:STOP:STEP or a,b,c."),
    runs: int = typer.Option(
        200, callback=number("--runs", 1), help="Seeded runs per rate and mode."
    ),
    jobs: int = typer.Option(
        0, callback=number("--jobs", 0), help="Worker processes (0: one per core)."
    ),
    out: Path = typer.Option(Path("out/loss"), help="Output directory."),
    scheduler: str | None = typer.Option(
        None, help="Dask scheduler address, e.g. tcp://HOST:8786 (runs on its workers)."
    ),
    kinds: list[str] = typer.Option(
        [LOSS_KINDS_DEFAULT],
        "--loss-kinds",
        help="Message kinds lost: some of events,acks,states (default: the paper's, "
        "events,acks). Repeatable: one pair of series per value.",
    ),
    handovers: list[str] = typer.Option(
        [HANDOVERS[0]],
        "--handover",
        help="Explicit hand-over: confirm (request, offer, accept, confirm) or pass (the "
        "paper's: one message passes the lead). Repeatable: one explicit series per value.",
    ),
) -> None:
    """Completion time versus message loss, explicit and implicit (paper Fig. 9)."""
    values = _check(scenario, "--rates", rates, 0.0, 1.0)
    variants = list(dict.fromkeys(loss_kinds_text(loss_kinds(text)) for text in kinds))
    for h in handovers:
        if h not in HANDOVERS:
            fail(f"--handover: must be one of {', '.join(HANDOVERS)}, not {h!r}", EXIT_BAD_INPUT)
    ways = [("explicit", h) for h in dict.fromkeys(handovers)] + [("implicit", "")]
    todo = [
        Job(
            (
                ("comm", comm),
                ("handover", h),
                ("loss_kinds", lost),
                ("loss", f"{rate:g}"),
                ("seed", str(seed)),
            ),
            str(scenario),
            seed,
            loss_p=rate,
            comm=comm,
            params={"handover": h} if h else {},
            loss_kinds=loss_kinds(lost),
        )
        for lost in variants
        for comm, h in ways
        for rate in values
        for seed in range(1, runs + 1)
    ]
    rows = _run(todo, out, _executor(jobs, scheduler))
    series, styles = _loss_series(rows, variants, len(ways) > 2)
    png = series_plot(
        series,
        out / "completion_vs_loss.png",
        xlabel="message loss rate",
        ylabel="completion time [s]",
        title="Completion time vs loss (mean, 95% CI)",
        styles=styles,
    )
    _table(series, "loss", rows)
    typer.echo(f"plot: {png}")


def _loss_series(
    rows: list[dict[str, str]], variants: list[str], by_handover: bool = False
) -> tuple[dict[str, dict[float, list[float]]], dict[str, dict[str, str]]]:
    """Completion times by comm mode (and lost kinds, if more than one variant; and the
    explicit hand-over, if by_handover), of the variants asked for; a line style per series
    (the first variant solid, others dashed; a pass hand-over dotted)."""
    series: dict[str, dict[float, list[float]]] = {}
    styles: dict[str, dict[str, str]] = {}
    for i, lost in enumerate(variants):
        mine = [_way(row, by_handover) for row in rows if row.get("loss_kinds") == lost]
        times = _by(mine, "comm", "loss", "sim_time_s", only_completed=True)
        for comm, by_x in sorted(times.items()):
            name = comm if len(variants) == 1 else f"{comm} ({lost.replace(',', ', ')} lost)"
            series[name] = by_x
            dotted = comm.endswith(", pass")
            styles[name] = {"linestyle": ":" if dotted else "-" if i == 0 else "--"}
            if comm in SERIES_COLORS:
                styles[name]["color"] = SERIES_COLORS[comm]
    return series, styles


def _way(row: dict[str, str], by_handover: bool) -> dict[str, str]:
    """The row with its explicit hand-over named in its comm column, if by_handover."""
    if by_handover and row.get("handover"):
        return {**row, "comm": f"{row['comm']}, {row['handover']}"}
    return row


def _by(
    rows: list[dict[str, str]], series: str, x: str, y: str, *, only_completed: bool
) -> dict[str, dict[float, list[float]]]:
    out: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if only_completed and row.get("completed") != "True":
            continue
        out[row[series]][float(row[x])].append(float(row[y]))
    return {k: dict(v) for k, v in out.items()}


def _table(series: dict[str, dict[float, list[float]]], x: str, rows: list[dict[str, Any]]) -> None:
    table = Table(title=f"mean completion time by {x} (runs that completed)")
    table.add_column(x)
    names = sorted(series)
    for name in names:
        table.add_column(f"{name} [s]")
        table.add_column("n")
    xs = sorted({v for s in series.values() for v in s})
    for xv in xs:
        cells = [f"{xv:g}"]
        for name in names:
            mean, half = mean_ci95(series[name].get(xv, []))
            cells += [f"{mean:.1f} ± {half:.1f}", str(len(series[name].get(xv, [])))]
        table.add_row(*cells)
    Console().print(table)


@app.command("tau")
def tau(
    scenario: Path = typer.Argument(..., help="Scenario file (search)."),
    taus: str = typer.Option("0:0.8:0.1", help="Thresholds τ START:STOP:STEP or a,b,c."),
    runs: int = typer.Option(100, callback=number("--runs", 1), help="Seeded runs per τ."),
    jobs: int = typer.Option(
        0, callback=number("--jobs", 0), help="Worker processes (0: one per core)."
    ),
    out: Path = typer.Option(Path("out/tau"), help="Output directory."),
    scheduler: str | None = typer.Option(
        None, help="Dask scheduler address, e.g. tcp://HOST:8786 (runs on its workers)."
    ),
    d_refs: list[float] = typer.Option(
        [],
        "--d-ref",
        help="The utility's distance scale d_ref in m (default: the scenario's). "
        "Repeatable: one curve per value.",
    ),
) -> None:
    """Completion time and deadlocks versus the reallocation threshold τ (paper Figs. 14, 15).

    The plots and tables hold every run in the directory's CSV of the d_ref values asked for,
    so sweeps of different τ ranges and run counts into one directory draw one figure.
    """
    values = _check(scenario, "--taus", taus, 0.0)
    check_numbers("--d-ref", d_refs, 0.0, above=True)
    variants = list(dict.fromkeys(f"{d:g}" for d in d_refs)) or [""]
    todo = [
        Job(
            (*((("d_ref_m", v),) if v else ()), ("tau", f"{t:g}"), ("seed", str(seed))),
            str(scenario),
            seed,
            tau=t,
            params={"d_ref_m": float(v)} if v else {},
        )
        for v in variants
        for t in values
        for seed in range(1, runs + 1)
    ]
    rows = _run(todo, out, _executor(jobs, scheduler))
    mine = {v: [row for row in rows if row.get("d_ref_m", "") == v] for v in variants}
    named = {v: (f", d_ref = {v} m" if len(variants) > 1 else "") for v in variants}
    fig14 = series_plot(
        {f"completed runs{named[v]}": completion_times(mine[v]) for v in variants},
        out / "tau_completion.png",
        xlabel="reallocation threshold τ",
        ylabel="completion time [s]",
        title="Completion time vs τ (mean of completed runs, 95% CI)",
    )
    locks, styles = _deadlock_series(mine, named)
    fig15 = interval_plot(
        locks,
        out / "tau_deadlocks.png",
        xlabel="reallocation threshold τ",
        ylabel="runs per 100",
        title="Deadlocks vs τ, by kind (95% Wilson interval)",
        styles=styles,
    )
    for v in variants:
        _tau_table(mine[v], f" (d_ref = {v} m)" if v else "")
    typer.echo(f"plots: {fig14} {fig15}")


KIND_LABELS = {
    "mechanism": "deadlocks (mechanism)",
    "navigation": "navigation failures",
    "other": "other timeouts",
    UNKNOWN: "deadlocks (kind unknown)",
}
KIND_COLORS = {"mechanism": "#c0392b", "navigation": "#7f8c8d", "other": "#d4ac0d"}


def _deadlock_series(
    mine: dict[str, list[dict[str, str]]], named: dict[str, str]
) -> tuple[dict[str, dict[float, tuple[float, float, float]]], dict[str, dict[str, str]]]:
    """Fig. 15's series: per d_ref variant, the mechanism's deadlocks and the navigation
    failures (and other kinds, if any) per 100 runs; the first variant solid, others dashed."""
    series: dict[str, dict[float, tuple[float, float, float]]] = {}
    styles: dict[str, dict[str, str]] = {}
    for i, (v, rows) in enumerate(mine.items()):
        for kind in kinds_present(rows):
            name = KIND_LABELS[kind] + named[v]
            series[name] = deadlocks_per_100(rows, kind)
            styles[name] = {"linestyle": "-" if i == 0 else "--"}
            if kind in KIND_COLORS:
                styles[name]["color"] = KIND_COLORS[kind]
    return series, styles


def _tau_table(rows: list[dict[str, str]], title: str) -> None:
    table = Table(title=f"search: completion time and deadlocks by τ{title}")
    for col in ("τ", "runs", "completed", "completion, s (95% CI)", "deadlocks /100 (95% CI)"):
        table.add_column(col)
    by, kinds = deadlocks_by_detector(rows), deadlocks_by_kind(rows)
    detectors = [*DETECTORS, *([UNKNOWN] if any(UNKNOWN in c for c in by.values()) else [])]
    names = [*KINDS, *([UNKNOWN] if any(UNKNOWN in c for c in kinds.values()) else [])]
    for name in detectors:
        table.add_column(f"by {name}")
    for name in names:
        table.add_column(name)
    times, locks, runs = completion_times(rows), deadlocks_per_100(rows), runs_per_tau(rows)
    for x in sorted(locks):
        mean, half = mean_ci95(times.get(x, []))
        p, low, high = locks[x]
        time_cell = f"{mean:.0f} ± {half:.0f}" if times.get(x) else "-"
        table.add_row(
            f"{x:g}",
            str(runs[x]),
            str(len(times.get(x, []))),
            time_cell,
            f"{p:.0f} [{low:.0f}, {high:.0f}]",
            *(str(by.get(x, {}).get(name, 0)) for name in detectors),
            *(str(kinds.get(x, {}).get(name, 0)) for name in names),
        )
    Console().print(table)
