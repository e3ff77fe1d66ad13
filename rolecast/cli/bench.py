"""`rolecast bench ...`: commands that print speed figures (measured here, never in the cores).

Each prints, beside its figure, a floor measured in the same run (pymunk alone, the pacing loop,
bare Zenoh peers); the measurements are in `rolecast.perf`.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rolecast.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, fail, guard, load_or_exit, number
from rolecast.perf.search import BENCH_SEARCH
from rolecast.perf.world import BENCH_WORLD

app = typer.Typer(help="Benchmarks that print figures.", no_args_is_help=True)


@app.command("world")
def world(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    seconds: float = typer.Option(
        120.0, "--seconds", callback=number("--seconds", 1), help="Sim seconds to time."
    ),
    repeat: int = typer.Option(
        4, "--repeat", callback=number("--repeat", 1), help="Timed windows (best is reported)."
    ),
    scenario: Path = typer.Option(BENCH_WORLD, help="The scene to run."),
    seed: int = typer.Option(1, help="Seed for placement and driving."),
) -> None:
    """Time the world: robots driving, sensing every 0.1 s; print steps/s and the RTF.

    `rtf` is the real-time factor of the time spent inside the world (acting, physics, sensing,
    building observations) in the best of `repeat` windows, as timeit reports the best run:
    other load on the machine only ever slows a window down. The median window and the figure
    including the bench's own driver are printed beside it.

    A scene with a task (e.g. a manipulation scene) is run for real instead, up to `seconds`
    of sim time, `repeat` times: the world's step and pymunk's space.step inside it, per step,
    from the fastest run, and their ratio.
    """
    from rolecast.perf import world as perf
    from scenarios import resolve_scenario

    sc = load_or_exit(scenario, seed, resolve=False)
    if perf.has_task(sc):  # placed by the run's seed, as `rolecast run` places it
        run = guard(lambda: perf.measure_run(sc, scenario, seed, seconds, repeat))
        typer.echo(json.dumps(run) if as_json else perf.report_run(run))
        return
    sc = resolve_scenario(sc, seed, str(scenario))
    result = perf.measure(sc, scenario, seed, seconds, repeat)
    typer.echo(json.dumps(result) if as_json else perf.report(result))


@app.command("search")
def search(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    repeat: int = typer.Option(
        3, "--repeat", callback=number("--repeat", 1), help="Identical runs (best is reported)."
    ),
    scenario: Path = typer.Option(BENCH_SEARCH, help="The search scenario to run."),
    seed: int = typer.Option(1, help="Seed of the run."),
    tau: float = typer.Option(0.0, callback=number("--tau", 0), help="Reallocation threshold τ."),
) -> None:
    """Time one paper-size search run in bench mode: world, 20 engines, bus and links.

    `rtf` is sim time over the wall time of the fastest of `repeat` identical runs (other load
    on the machine only ever slows a run down); the median and the CPU-time figure are printed
    beside it.
    """
    from rolecast.perf import search as perf
    from scenarios import load_scenario

    # placed by the run's seed, as `rolecast run` places it
    sc = guard(lambda: load_scenario(scenario))
    result = perf.measure(sc, scenario, seed, tau, repeat)
    typer.echo(json.dumps(result) if as_json else perf.report(result))


@app.command("scale")
def scale(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    robots: str = typer.Option("20,100,1000", help="Team sizes, comma-separated."),
    range_m: float = typer.Option(
        0.0, "--range-m", callback=number("--range-m", 0), help="Radio range (0: unlimited)."
    ),
    seconds: float = typer.Option(
        30.0, "--seconds", callback=number("--seconds", 1), help="Sim seconds per size."
    ),
    seed: int = typer.Option(1, help="Seed of every run."),
) -> None:
    """The search task at the paper's density for each team size: sim seconds per wall second
    (rtf), µs per robot per tick, deliveries per tick, peak RSS; and beside them pymunk alone
    on the same space (the physics floor). Each size runs in its own process."""
    from rolecast.perf import scale as perf

    sizes = guard(lambda: _sizes(robots))
    result = guard(lambda: perf.measure(sizes, range_m or None, seconds, seed))
    typer.echo(json.dumps(result) if as_json else perf.report(result))


@app.command("view")
def view(
    recordings: list[Path] = typer.Argument(..., help="Recordings (.rrd) to open."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    repeat: int = typer.Option(
        3, "--repeat", callback=number("--repeat", 1), help="Times each is opened (median)."
    ),
) -> None:
    """Time how long each recording takes to open in rerun's web viewer (headless Chromium),
    beside the floor: a recording of one point, opened in turn with them in the same run."""
    from rolecast.perf import view as perf
    from rolecast.recording.snapshot import browser_problem
    from rolecast.recording.tools import RecordingError

    for path in recordings:
        if not path.is_file():
            fail(f"{path}: no such recording", EXIT_BAD_INPUT)
    problem = browser_problem()
    if problem is not None:
        fail(f"bench view: {problem}", EXIT_BAD_INPUT)
    try:
        result = perf.measure(recordings, repeat, lambda line: typer.echo(line, err=True))
    except RecordingError as exc:
        fail(f"bench view: {exc}", EXIT_FAILED)
    typer.echo(json.dumps(result) if as_json else perf.report(result))


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--robots: need comma-separated team sizes, got {text!r}") from None
    if not sizes or min(sizes) < 2 or max(sizes) > 10_000:
        raise ValueError(f"--robots: team sizes must be 2..10000, got {text!r}")
    return sizes


@app.command("team")
def team(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    seconds: float = typer.Option(
        60.0, callback=number("--seconds", 5), help="Wall seconds to measure."
    ),
    scenario: Path | None = typer.Option(None, help="Scenario (default: the search scenario)."),
    floor_s: float = typer.Option(
        20.0,
        "--floor-seconds",
        callback=number("--floor-seconds", 0),
        help="Wall seconds per floor measurement (0: none).",
    ),
    secure: bool = typer.Option(
        False, help="Also run the same team secured (mTLS, access control) and measure it."
    ),
) -> None:
    """A 21-process team at 10 Hz: world overrun, robot CPU and RSS, robot-to-robot latency,
    where a tick's time goes (with --secure, the secured team's too); then the floor: the same
    pacing and bare Zenoh peers on this machine without the team, and the team against it."""
    from rolecast.perf.team import measure, report

    def say(line: str) -> None:
        typer.echo(line, err=True)

    result = guard(lambda: measure(scenario, seconds, say, floor_s=floor_s or None, secure=secure))
    typer.echo(json.dumps(result) if as_json else report(result))
