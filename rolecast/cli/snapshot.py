"""`rolecast snapshot`: screenshots of a recording in rerun's web viewer at given sim times."""

from __future__ import annotations

from pathlib import Path

import typer

from rolecast.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, fail

EXIT_INTERRUPTED = 130


def register(app: typer.Typer) -> None:
    """Add the snapshot command to the root app."""
    app.command("snapshot")(snapshot)


def shot_paths(out: Path, times: list[float]) -> list[Path]:
    """`out` for one time; for several, one file per time beside it (shot-5.1.png)."""
    if len(times) == 1:
        return [out]
    return [out.with_name(f"{out.stem}-{t:g}{out.suffix or '.png'}") for t in times]


def snapshot(
    path: Path = typer.Argument(..., help="A recording (.rrd)."),
    at: list[float] = typer.Option(
        ..., "--at", help="Sim time of a screenshot, in seconds (repeatable)."
    ),
    out: Path = typer.Option(Path("shot.png"), help="The PNG (one per --at: name-<t>.png)."),
    width: int = typer.Option(1280, min=320, help="Window width in pixels."),
    height: int = typer.Option(720, min=240, help="Window height in pixels."),
) -> None:
    """Screenshot a recording as a user sees it: rerun's web viewer in headless Chromium."""
    from rolecast.recording.snapshot import snapshot as take
    from rolecast.recording.tools import RecordingError

    if not path.is_file():
        fail(f"{path}: no such recording", EXIT_BAD_INPUT)
    if any(t < 0 for t in at):
        fail("--at: sim times must be >= 0", EXIT_BAD_INPUT)
    pngs = shot_paths(out, at)
    try:
        shots = take(path, list(zip(at, pngs, strict=True)), size_px=(width, height))
    except RecordingError as exc:
        fail(f"snapshot of {path}: {exc}", EXIT_FAILED)
    except KeyboardInterrupt:  # the server, node and Chromium are ended by now
        fail("snapshot interrupted", EXIT_INTERRUPTED)
    for shot in shots.shots:
        typer.echo(f"{shot.path} (t = {shot.t_s:g} s)")
    typer.echo(f"loaded in {shots.load_s:.1f} s")
