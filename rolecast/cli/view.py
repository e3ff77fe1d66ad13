"""`rolecast view` opens a recording; `rolecast replay` re-runs a bench run and compares traces.

A bench run depends only on its scenario and seed (and the options), so replaying it must take
exactly the same transitions. The reference is a trace hash (`--trace-hash`), a run's JSON
summary (`--from`, as `rolecast run --json` prints it: its role changes name the first
difference), or, with neither, a second run of the same seed (a determinism check).
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from rolecast.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    LOSS_HELP,
    LOSS_KINDS_DEFAULT,
    LOSS_KINDS_HELP,
    TAU_HELP,
    Comm,
    check_loss_kinds,
    loss_kinds,
    number,
)
from scenarios import ScenarioError, load_scenario

if TYPE_CHECKING:
    from rolecast.sim.trace import Trace
    from rolecast.sim.world_run import WorldRun

VIEWER_START_S = 2.0  # a viewer that fails (no GPU, bad file) exits within this


def register(app: typer.Typer) -> None:
    """Add the view and replay commands to the root app."""
    app.command("view")(view)
    app.command("replay")(replay)


def _fail(message: str, code: int) -> typer.Exit:
    typer.echo(message, err=True)
    return typer.Exit(code)


def view(path: Path = typer.Argument(..., help="A recording (.rrd) to open.")) -> None:
    """Open a recording in the rerun viewer (a new window, or the viewer already running)."""
    from rolecast.recording.tools import rerun_binary, viewer_problem

    if not path.is_file():
        raise _fail(f"error: {path}: no such recording", EXIT_BAD_INPUT)
    problem = viewer_problem()
    binary = rerun_binary()
    if problem is not None or binary is None:
        raise _fail(f"error: cannot open {path}: {problem}", EXIT_FAILED)
    with tempfile.TemporaryFile() as log:
        viewer = subprocess.Popen(
            [str(binary), str(path)],
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,  # the viewer outlives this command
        )
        try:
            code = viewer.wait(timeout=VIEWER_START_S)
        except subprocess.TimeoutExpired:
            typer.echo(f"viewer: opened {path}")
            return
        log.seek(0)
        lines = log.read().decode(errors="replace").strip().splitlines()
    if code != 0:
        tail = lines[-1] if lines else f"exit code {code}"
        raise _fail(f"error: the rerun viewer could not open {path}: {tail}", EXIT_FAILED)
    typer.echo(f"viewer: sent {path} to the running viewer")


def replay(
    scenario: Path = typer.Argument(..., help="The scenario file of the run."),
    seed: int | None = typer.Option(None, help="Root seed (default: the --from run's, else 1)."),
    loss: float | None = typer.Option(None, callback=number("--loss", 0, 1), help=LOSS_HELP),
    kinds: str | None = typer.Option(
        None,
        "--loss-kinds",
        callback=check_loss_kinds,
        help=LOSS_KINDS_HELP + " Default: the --from run's, else events,acks.",
    ),
    comm: Comm | None = typer.Option(None, help="Role exchange: explicit or implicit."),
    tau: float | None = typer.Option(None, callback=number("--tau", 0), help=TAU_HELP),
    trace_hash: str | None = typer.Option(None, help="The trace hash the run must give."),
    from_run: Path | None = typer.Option(
        None, "--from", help="A run's JSON summary (rolecast run --json) to compare with."
    ),
) -> None:
    """Re-run a bench run from its seed and scenario; check that its trace is identical."""
    if trace_hash is not None and from_run is not None:
        raise _fail("error: give --trace-hash or --from, not both", EXIT_BAD_INPUT)
    ref = _reference(from_run) if from_run is not None else {}
    opts = {
        "seed": seed if seed is not None else int(ref.get("seed", 1)),
        "loss_p": loss if loss is not None else float(ref.get("loss", 0.0)),
        "loss_kinds": loss_kinds(kinds or _kinds_of(ref)),
        "comm": comm.value if comm is not None else ref.get("comm"),
        "tau": tau,
    }
    first = _run(scenario, opts)
    if from_run is not None:
        problem = _compare_summary(first.summary, ref)
    elif trace_hash is not None:
        problem = _compare_hash(first.summary["trace_hash"], trace_hash)
    else:
        problem = first_difference(first.bench.trace, _run(scenario, opts).bench.trace)
    if problem is not None:
        raise _fail(f"differs: {problem}", EXIT_FAILED)
    s = first.summary
    transitions = len(first.bench.trace.transitions)
    typer.echo(f"identical: trace {s['trace_hash']} ({transitions} transitions, seed {s['seed']})")


def _kinds_of(ref: dict[str, Any]) -> str:
    """The --from run's loss kinds; a summary written before it had them lost every kind."""
    if not ref:
        return LOSS_KINDS_DEFAULT
    kinds = ref.get("loss_kinds", "events,acks,states")
    return kinds if isinstance(kinds, str) else LOSS_KINDS_DEFAULT


def _reference(path: Path) -> dict[str, Any]:
    try:
        ref = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        message = f"error: --from {path}: cannot read a run summary ({exc})"
        raise _fail(message, EXIT_BAD_INPUT) from None
    if not isinstance(ref, dict) or not isinstance(ref.get("trace_hash"), str):
        raise _fail(f"error: --from {path}: no trace_hash (not a run summary)", EXIT_BAD_INPUT)
    return ref


def _run(path: Path, opts: dict[str, Any]) -> WorldRun:
    from rolecast.sim.world_run import RunOptions, run

    try:
        return run(load_scenario(path), RunOptions(**opts))
    except ScenarioError as exc:
        problems = "; ".join(exc.problems)
        raise _fail(f"{exc.source}: {problems}", EXIT_BAD_INPUT) from None
    except ValueError as exc:
        raise _fail(f"error: {path}: {exc}", EXIT_BAD_INPUT) from None


def _compare_hash(got: str, expected: str) -> str | None:
    if got == expected:
        return None
    return (
        f"trace hash {got} is not {expected} (a hash cannot name the transition; "
        "--from RUN.json can)"
    )


def _compare_summary(summary: dict[str, Any], ref: dict[str, Any]) -> str | None:
    """The first role change that differs from the reference run's, else a hash mismatch."""
    got, want = summary["role_changes"], ref.get("role_changes")
    if isinstance(want, list):
        for i, (g, w) in enumerate(zip(got, want, strict=False)):
            if list(g) != list(w):
                return f"role change #{i}: expected {_change(w)}, got {_change(g)}"
        if len(got) != len(want):
            i = min(len(got), len(want))
            extra = got[i] if len(got) > len(want) else want[i]
            side = "the replay has" if len(got) > len(want) else "the reference has"
            return f"role change #{i}: only {side} {_change(extra)}"
    return _compare_hash(summary["trace_hash"], ref["trace_hash"])


def _change(row: Any) -> str:
    t_s, robot, source, target = row
    return f"t={t_s} s robot {robot} {source} → {target}"


def first_difference(a: Trace, b: Trace) -> str | None:
    """The first transition (then engine event) where traces a and b differ, else None."""
    if a.initial != b.initial:
        return f"initial roles {a.initial} vs {b.initial}"
    for kind, xs, ys in (
        ("transition", a.transitions, b.transitions),
        ("event", a.events, b.events),
    ):
        for i, (x, y) in enumerate(zip(xs, ys, strict=False)):
            if x != y:
                return f"{kind} #{i}: {x} vs {y}"
        if len(xs) != len(ys):
            i = min(len(xs), len(ys))
            return f"{kind} #{i}: only one run has {(xs if len(xs) > len(ys) else ys)[i]}"
    return None
