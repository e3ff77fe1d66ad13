"""Sweeps on a real Dask cluster: a ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1 (free ports), run by the CLI's ``--scheduler`` as a user would."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMM = ROOT / "scenarios" / "manipulation" / "comm-failure.toml"
DASK = Path(sys.executable).with_name("dask")
WAIT_S = 60.0


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [str(DASK), *args], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip


def _end(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def _until(done: Callable[[], bool], what: str, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.1)


class Cluster:
    """A scheduler and its workers, each in its own process group (ended by `close`)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.workers: list[subprocess.Popen[bytes]] = []
        self.procs.append(
            _start(
                ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(self.file)],
                tmp / "scheduler.log",
            )
        )  # fmt: skip
        _until(lambda: self.file.exists() and self.file.stat().st_size > 0, "scheduler file")
        self.address = str(json.loads(self.file.read_text())["address"])

    def add_worker(self) -> subprocess.Popen[bytes]:
        n = len(self.workers)
        proc = _start(
            ["worker", "--scheduler-file", str(self.file), "--host", "127.0.0.1", "--nthreads",
             "1", "--no-nanny", "--no-dashboard", "--name", f"w{n}"],
            self.tmp / f"worker{n}.log",
        )  # fmt: skip
        self.procs.append(proc)
        self.workers.append(proc)
        return proc

    def wait_for_workers(self, n: int) -> None:
        from dask.distributed import Client

        with Client(self.address, timeout=WAIT_S) as client:
            client.wait_for_workers(n, timeout=WAIT_S)

    def close(self) -> None:
        for proc in reversed(self.procs):
            _end(proc)


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path)
    try:
        c.add_worker()
        c.add_worker()
        c.wait_for_workers(2)
        yield c
    finally:
        c.close()


def _sweep(out: Path, runs: int, *extra: str) -> subprocess.Popen[bytes]:
    args = ["sweep", "loss", str(COMM), "--rates", "0,0.6", "--runs", str(runs), "--out", str(out)]
    return subprocess.Popen(
        [sys.executable, "-m", "rolecast.cli", *args, *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def _rows(out: Path) -> list[dict[str, str]]:
    path = out / "runs.csv"
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _key(row: dict[str, str]) -> tuple[str, str, str]:
    return row["comm"], row["loss"], row["seed"]


def _finish(proc: subprocess.Popen[bytes]) -> str:
    try:
        out, _ = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    text = out.decode(errors="replace")
    assert proc.returncode == 0, text[-2000:]
    return text


@pytest.mark.slow  # a real cluster: in CI's slow set, not the default run
def test_a_sweep_on_a_dask_cluster_gives_the_local_pools_rows(
    cluster: Cluster, tmp_path: Path
) -> None:
    _finish(_sweep(tmp_path / "local", 2, "--jobs", "1"))
    _finish(_sweep(tmp_path / "dask", 2, "--scheduler", cluster.address))
    local, remote = _rows(tmp_path / "local"), _rows(tmp_path / "dask")
    assert len(local) == len(remote) == 8
    by_key = {_key(r): r["trace_hash"] for r in local}
    assert {_key(r): r["trace_hash"] for r in remote} == by_key  # the same runs, bit for bit


@pytest.mark.slow  # a real cluster: in CI's slow set, not the default run
def test_a_worker_killed_mid_sweep_leaves_every_row_exactly_once(
    cluster: Cluster, tmp_path: Path
) -> None:
    out = tmp_path / "dask"
    sweep = _sweep(out, 5, "--scheduler", cluster.address)
    try:
        _until(lambda: len(_rows(out)) >= 2 or sweep.poll() is not None, "first rows")
        assert sweep.poll() is None, "the sweep ended before a worker could be killed"
        victim = cluster.workers[0]
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait(10)
        _finish(sweep)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait(10)
    rows = _rows(out)
    keys = [_key(r) for r in rows]
    assert len(keys) == len(set(keys)) == 20
    assert all(r["completed"] == "True" for r in rows)


def test_no_scheduler_there_is_one_line_and_exit_2(tmp_path: Path) -> None:
    from rolecast.recording.snapshot import free_port  # a port nothing listens on

    proc = _sweep(tmp_path, 1, "--scheduler", f"tcp://127.0.0.1:{free_port()}")
    out, _ = proc.communicate(timeout=120)
    text = out.decode().strip()
    assert proc.returncode == 2, text
    assert text.startswith("error: no Dask scheduler at") and len(text.splitlines()) == 1
