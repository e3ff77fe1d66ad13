"""Sweeps: one row per run, resumable, plots written; the range syntax; the timeline plot."""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from rolecast.cli.app import app
from rolecast.cli.sweep import deadlocks_by_detector
from rolecast.experiments.plots import mean_ci95
from rolecast.experiments.sweep import ROW_FIELDS, Job, parse_range, pending, run_job, run_sweep

COMM = Path(__file__).resolve().parents[1] / "scenarios" / "manipulation" / "comm-failure.toml"


def read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_parse_range() -> None:
    assert parse_range("0:0.9:0.1") == [round(0.1 * i, 10) for i in range(10)]
    assert parse_range("0.2,0.5") == [0.2, 0.5]
    with pytest.raises(ValueError, match="START:STOP:STEP"):
        parse_range("0:1:0")


def test_mean_ci95_widens_with_spread_and_narrows_with_n() -> None:
    mean, half = mean_ci95([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.30 * 1.0 / 3**0.5, rel=1e-3)
    assert mean_ci95([5.0, 5.0, 5.0])[1] == 0.0
    assert mean_ci95([1.0, 3.0] * 50)[1] < half


def test_loss_sweep_writes_rows_resumes_and_plots(tmp_path: Path) -> None:
    runner = CliRunner()
    args = [
        "sweep",
        "loss",
        str(COMM),
        "--rates",
        "0,0.6",
        "--runs",
        "2",
        "--jobs",
        "1",
        "--out",
        str(tmp_path),
    ]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    rows = read(tmp_path / "runs.csv")
    assert len(rows) == 8
    assert {(r["comm"], r["loss"]) for r in rows} == {
        (c, x) for c in ("explicit", "implicit") for x in ("0", "0.6")
    }
    assert all(r["completed"] == "True" and r["two_leaders"] == "0" for r in rows)
    png = tmp_path / "completion_vs_loss.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    second = runner.invoke(app, args)
    assert second.exit_code == 0
    assert len(read(tmp_path / "runs.csv")) == 8  # nothing re-run


def test_sweep_rejects_a_bad_range(tmp_path: Path) -> None:
    out = CliRunner().invoke(
        app, ["sweep", "loss", str(COMM), "--rates", "1:0:0.1", "--out", str(tmp_path)]
    )
    assert out.exit_code == 2
    assert "START:STOP:STEP" in out.stderr


def test_timeline_plot_is_written(tmp_path: Path) -> None:
    png = tmp_path / "timeline.png"
    out = CliRunner().invoke(app, ["plot", "timeline", str(COMM), "--out", str(png)])
    assert out.exit_code == 0, out.output
    assert png.stat().st_size > 10_000


# -- deadlock_by: the detector that ended a deadlocked run -------------------------------------

SMALL = Path(__file__).resolve().parents[1] / "scenarios" / "search" / "small.toml"
OLD_FIELDS = [f for f in ("tau", "seed", *ROW_FIELDS) if f != "deadlock_by"]


class _Canned:
    """An executor that runs nothing: each job's row is made up from its key."""

    def __init__(self) -> None:
        self.ran: list[Job] = []

    def map_unordered(
        self, fn: Callable[[Job], dict[str, Any]], items: Sequence[Job]
    ) -> Iterator[dict[str, Any]]:
        for job in items:
            self.ran.append(job)
            yield {**dict(job.key), "deadlocked": True, "deadlock_by": "timeout"}


def _write(path: Path, fields: Sequence[str], rows: Sequence[dict[str, str]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields), restval="")
        writer.writeheader()
        writer.writerows(rows)


def test_a_csv_from_before_deadlock_by_resumes_and_gains_the_column(tmp_path: Path) -> None:
    out = tmp_path / "runs.csv"
    old = {"tau": "0", "seed": "1", "completed": "False", "deadlocked": "True"}
    _write(out, OLD_FIELDS, [{**old, "sim_time_s": "900.0", "trace_hash": "abc"}])
    jobs = [Job((("tau", "0"), ("seed", str(s))), str(SMALL), s, tau=0.0) for s in (1, 2)]
    canned = _Canned()
    rows = run_sweep(jobs, out, canned)
    assert [j.seed for j in canned.ran] == [2]  # seed 1 was in the old file: not run again
    assert "deadlock_by" in out.read_text().splitlines()[0].split(",")
    assert len(rows) == 2 and all(None not in row for row in rows)  # every row fits the header
    first, second = sorted(rows, key=lambda r: r["seed"])
    assert first["deadlock_by"] == "" and first["trace_hash"] == "abc"
    assert first["sim_time_s"] == "900.0" and first["deadlocked"] == "True"
    assert second["deadlock_by"] == "timeout"
    assert pending(jobs, out) == 0


def test_a_run_row_carries_the_detector_or_nothing() -> None:
    ok = run_job(Job((("tau", "0"), ("seed", "1")), str(SMALL), 1, tau=0.0))
    assert ok["completed"] is True and ok["deadlock_by"] == "" and ok["deadlock_kind"] == ""
    assert list(ok)[:5] == ["tau", "seed", "completed", "deadlocked", "deadlock_by"]


def test_the_tau_table_splits_deadlocks_by_detector_and_kind(tmp_path: Path) -> None:
    base = {"completed": "False", "deadlocked": "True", "sim_time_s": "50.0"}
    done = {"completed": "True", "deadlocked": "False", "deadlock_by": "", "sim_time_s": "80.0"}
    rows = [
        {
            "tau": "0",
            "seed": "1",
            **base,
            "deadlock_by": "supervisor",
            "deadlock_kind": "mechanism",
        },
        {"tau": "0", "seed": "2", **done},
        {
            "tau": "0.8",
            "seed": "1",
            **base,
            "deadlock_by": "timeout",
            "deadlock_kind": "navigation",
        },
        {
            "tau": "0.8",
            "seed": "2",
            **base,
            "deadlock_by": "supervisor",
            "deadlock_kind": "mechanism",
        },
    ]
    assert deadlocks_by_detector(rows) == {
        0.0: {"supervisor": 1, "timeout": 0},
        0.8: {"supervisor": 1, "timeout": 1},
    }
    _write(tmp_path / "runs.csv", ["tau", "seed", *ROW_FIELDS], rows)  # every run is done
    args = ["sweep", "tau", str(SMALL), "--taus", "0,0.8", "--runs", "2", "--jobs", "1"]
    out = CliRunner().invoke(app, [*args, "--out", str(tmp_path)], env={"COLUMNS": "240"})
    assert out.exit_code == 0, out.output
    assert "by unknown" not in out.stdout and "unknown" not in out.stdout
    table = _cells(out.stdout)
    assert table["0.8"]["by supervisor"] == "1" and table["0.8"]["by timeout"] == "1"
    assert table["0"]["by supervisor"] == "1" and table["0"]["by timeout"] == "0"
    assert table["0.8"]["mechanism"] == "1" and table["0.8"]["navigation"] == "1"
    assert table["0"]["mechanism"] == "1" and table["0"]["navigation"] == "0"
    assert table["0"]["other"] == table["0.8"]["other"] == "0"
    assert (tmp_path / "tau_deadlocks.png").stat().st_size > 10_000


def _cells(stdout: str) -> dict[str, dict[str, str]]:
    """A rich table's rows by their first cell, each cell by its column's heading."""
    head = next(line for line in stdout.splitlines() if "┃" in line and "τ" in line)
    names = [c.strip() for c in head.split("┃")[1:-1]]
    rows = [line.split("│")[1:-1] for line in stdout.splitlines() if "│" in line]
    return {r[0].strip(): dict(zip(names, (c.strip() for c in r), strict=True)) for r in rows}


def test_deadlocks_without_a_detector_are_counted_as_unknown() -> None:
    rows = [{"tau": "0.2", "seed": "1", "deadlocked": "True"}]  # a row from an old CSV
    assert deadlocks_by_detector(rows) == {0.2: {"supervisor": 0, "timeout": 0, "unknown": 1}}
