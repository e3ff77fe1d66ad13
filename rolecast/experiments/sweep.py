"""Sweeps: many seeded bench runs fanned out over an executor, one CSV row per run.

A sweep is resumable: rows already in the CSV (same key) are not run again, and every row is
appended and flushed as soon as its run ends, so an interrupted sweep loses only runs in flight.
A CSV written before a column was added (``deadlock_by``, say) is rewritten once with the full
header, its rows keeping their values and the new column empty, then appended to as usual.
The executor is pluggable: a local process pool by default; any object with ``map_unordered``
will do (e.g. one backed by a Dask cluster, see ``DaskExecutor``).
"""

from __future__ import annotations

import csv
import importlib
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

from netem.faults import DEFAULT_LOSS_KINDS

J = TypeVar("J")  # a job: any picklable item a worker can run


def parse_range(text: str) -> list[float]:
    """'0:0.9:0.1' -> [0.0, 0.1, ..., 0.9]; '0.1,0.5' -> [0.1, 0.5]; ValueError otherwise."""
    if ":" not in text:
        values = [float(x) for x in text.split(",") if x.strip()]
        _finite(text, values)
        return values
    parts = [float(x) for x in text.split(":")]
    _finite(text, parts)
    if len(parts) != 3 or parts[2] <= 0 or parts[1] < parts[0]:
        raise ValueError(f"{text!r}: expected START:STOP:STEP with STEP > 0 and STOP >= START")
    start, stop, step = parts
    count = round((stop - start) / step) + 1
    return [round(start + i * step, 10) for i in range(count)]


def _finite(text: str, values: list[float]) -> None:
    if not values or not all(math.isfinite(x) for x in values):
        raise ValueError(f"{text!r}: expected finite numbers")


@dataclass(frozen=True)
class Job:
    """One run of a sweep: its key columns and its arguments."""

    key: tuple[tuple[str, str], ...]
    scenario: str
    seed: int
    loss_p: float = 0.0
    comm: str | None = None
    tau: float | None = None
    params: dict[str, Any] = field(default_factory=dict)
    loss_kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS  # the message kinds loss_p applies to

    def key_str(self) -> tuple[str, ...]:
        """The key as strings, as it reads back from the CSV."""
        return tuple(v for _, v in self.key)


ROW_FIELDS = (
    "completed",
    "deadlocked",
    "deadlock_by",  # "supervisor" | "timeout" | empty (search runs; empty when not deadlocked)
    "deadlock_kind",  # "mechanism" | "navigation" | "other" | empty (tasks.search_deadlock)
    "sim_time_s",
    "leader_changes",
    "two_leaders",
    "dropped",
    "reallocations",
    "objects_delivered",
    "value_delivered",
    "messages_sent",
    "messages_lost",
    "retransmissions",
    "trace_hash",
)


def run_job(job: Job) -> dict[str, Any]:
    """Run one job in this process; the CSV row (key columns first)."""
    from rolecast.sim.world_run import RunOptions, run_file

    opts = RunOptions(
        seed=job.seed,
        loss_p=job.loss_p,
        loss_kinds=job.loss_kinds,
        comm=job.comm,
        tau=job.tau,
        params=dict(job.params),
    )
    summary = run_file(Path(job.scenario), opts).summary
    row: dict[str, Any] = dict(job.key)
    for name in ROW_FIELDS:
        value = summary.get(name, "")
        row[name] = "" if value is None else value
    return row


class Executor(Protocol):
    """Runs fn over items, yielding results as they finish (in any order)."""

    def map_unordered(
        self, fn: Callable[[J], dict[str, Any]], items: Sequence[J]
    ) -> Iterator[dict[str, Any]]: ...


class LocalPool:
    """A pool of worker processes on this machine (jobs=1 runs in-process)."""

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)

    def map_unordered(
        self, fn: Callable[[J], dict[str, Any]], items: Sequence[J]
    ) -> Iterator[dict[str, Any]]:
        """Yield fn(item) for every item, as each finishes."""
        if self.jobs == 1:
            yield from (fn(item) for item in items)
            return
        with ProcessPoolExecutor(max_workers=self.jobs) as pool:
            todo = iter(items)
            running: set[Future[dict[str, Any]]] = set()
            try:
                for item in todo:  # keep a bounded number in flight
                    running.add(pool.submit(fn, item))
                    if len(running) >= 4 * self.jobs:
                        done, running = _drain(running)
                        yield from (f.result() for f in done)
                while running:
                    done, running = _drain(running)
                    yield from (f.result() for f in done)
            finally:
                for f in running:
                    f.cancel()


def _drain(running: set[Future[dict[str, Any]]]) -> tuple[set[Future[Any]], set[Future[Any]]]:
    done, pending = wait(running, return_when=FIRST_COMPLETED)
    return done, pending


class DaskExecutor:
    """Runs the jobs on a Dask cluster (``pip install 'rolecast[cluster]'``; a ``dask
    scheduler`` and ``dask worker`` processes that import rolecast and see the scenario files
    at the same paths). A worker that dies mid-job has its jobs run again on the others (Dask
    reschedules the tasks of a lost worker); each job's row is yielded once, as it finishes."""

    def __init__(self, address: str, timeout_s: float = 10.0) -> None:
        try:
            self._dask: Any = importlib.import_module("dask.distributed")
        except ImportError:
            raise ValueError("--scheduler needs Dask: pip install 'rolecast[cluster]'") from None
        try:
            self.client: Any = self._dask.Client(address, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(f"no Dask scheduler at {address!r}: {exc}") from None

    def map_unordered(
        self, fn: Callable[[J], dict[str, Any]], items: Sequence[J]
    ) -> Iterator[dict[str, Any]]:
        """Yield results as the cluster finishes them (the client closes at the end)."""
        try:
            futures = self.client.map(fn, list(items), pure=False)
            for future in self._dask.as_completed(futures):
                yield future.result()
        finally:
            self.client.close()


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows already in a sweep's CSV (none if it does not exist)."""
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def upgrade_header(path: Path, fields: Sequence[str]) -> list[str]:
    """The columns to append rows to `path` with: `fields` for a new file; else the file's
    header, after rewriting the file (atomically) with `fields` first if it lacks any of them
    (the rows keep their values; the missing columns are left empty)."""
    if not path.exists() or path.stat().st_size == 0:
        return list(fields)
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        header = list(reader.fieldnames or [])
        if all(name in header for name in fields):
            return header
        rows = list(reader)
    columns = [*fields, *(name for name in header if name not in fields)]
    tmp = path.with_name(path.name + ".upgrade")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return columns


def run_sweep(
    jobs: Sequence[Job],
    out_csv: Path,
    executor: Executor,
    on_row: Callable[[dict[str, Any]], None] = lambda row: None,
) -> list[dict[str, str]]:
    """Run the jobs not yet in out_csv, appending each row as it ends; all rows at the end."""
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    existing = read_rows(out_csv)
    key_names = [k for k, _ in jobs[0].key] if jobs else []
    done = {tuple(row.get(k, "") for k in key_names) for row in existing}
    todo = [job for job in jobs if job.key_str() not in done]
    fields = upgrade_header(out_csv, [*key_names, *ROW_FIELDS])
    append_rows(out_csv, fields, executor.map_unordered(run_job, todo), on_row)
    return read_rows(out_csv)


def append_rows(
    out_csv: Path,
    fields: Sequence[str],
    rows: Iterable[dict[str, Any]],
    on_row: Callable[[dict[str, Any]], None],
) -> list[dict[str, Any]]:
    """Append each row to out_csv as it comes (flushed and synced, so a stopped batch resumes
    where it was); the rows appended."""
    new_file = not out_csv.exists() or out_csv.stat().st_size == 0
    written = []
    with out_csv.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        if new_file:
            writer.writeheader()
        for row in rows:
            writer.writerow(row)
            fh.flush()
            os.fsync(fh.fileno())
            written.append(row)
            on_row(row)
    return written


def pending(jobs: Iterable[Job], out_csv: Path) -> int:
    """How many of the jobs are not yet in out_csv."""
    jobs = list(jobs)
    if not jobs:
        return 0
    key_names = [k for k, _ in jobs[0].key]
    done = {tuple(row.get(k, "") for k in key_names) for row in read_rows(out_csv)}
    return sum(1 for job in jobs if job.key_str() not in done)
