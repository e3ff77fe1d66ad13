"""rerun's tools without importing rerun: the viewer binary, display checks, probes, merge.

`rolecast view`, the team launcher and `Recorder` use these; none of them imports the rerun
SDK (about 0.8 s and 90 MB), so a command that only opens a file or merges files stays light.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import FrameType
from typing import Protocol
from urllib.parse import urlsplit

VIEWER_PORT = 9876
CONNECT_TIMEOUT_S = 0.5
MERGE_TIMEOUT_S = 120.0
INSTALL_HINT = "pip install 'rolecast[record]'"


class RecordingError(RuntimeError):
    """Recording cannot be done as asked (rerun-sdk missing, merge failed)."""


class Closable(Protocol):
    """Something to flush and close on a signal (a `Recorder`)."""

    def close(self) -> None: ...


def rerun_binary() -> Path | None:
    """The rerun executable shipped with rerun-sdk (viewer and `rrd` tools), if installed."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        return None
    path = Path(spec.origin).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    return path if path.exists() else None


def viewer_problem() -> str | None:
    """Why a viewer window cannot open here (no viewer binary, no display), or None."""
    if rerun_binary() is None:
        return f"no rerun viewer installed ({INSTALL_HINT})"
    no_display = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and no_display:
        return "no display for the rerun viewer (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def address_of(url: str) -> tuple[str, int] | None:
    """(host, port) of a viewer URL such as rerun+http://127.0.0.1:9876/proxy, or None."""
    try:
        parts = urlsplit(url)
        return (parts.hostname, parts.port or VIEWER_PORT) if parts.hostname else None
    except ValueError:
        return None


def reachable(address: tuple[str, int]) -> bool:
    """True if something accepts a TCP connection there within CONNECT_TIMEOUT_S."""
    try:
        with socket.create_connection(address, timeout=CONNECT_TIMEOUT_S):
            return True
    except OSError:
        return False


def merge(paths: Sequence[Path], out: Path) -> Path:
    """Merge the per-process recordings of one run into `out`, compacted (`rerun rrd
    optimize`, which merges as `rrd merge` does and also joins small chunks)."""
    binary = rerun_binary()
    if binary is None:
        raise RecordingError(f"merging recordings needs rerun-sdk ({INSTALL_HINT})")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    cmd = [str(binary), "rrd", "optimize", "-o", str(tmp), *(str(p) for p in paths)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=MERGE_TIMEOUT_S, check=False)
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RecordingError(f"rerun rrd optimize failed: {tail}")
    os.replace(tmp, out)
    return out


def compact(path: Path) -> Path:
    """Rewrite a recording in place with its chunks compacted, so that it opens fast: the SDK
    writes many small chunks as a run goes (one per entity per flush), the viewer pays per
    chunk on opening."""
    return merge([path], path)


def flush_on_signals(
    recorder: Closable, signals: Iterable[signal.Signals] = (signal.SIGTERM, signal.SIGINT)
) -> Callable[[], None]:
    """Close (flush) `recorder` on these signals, then act as the previous handler would.

    Returns the function that puts the previous handlers back. Outside the main thread, where
    Python allows no signal handlers, nothing is installed.
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {sig: signal.getsignal(sig) for sig in signals}

    def handler(signum: int, frame: FrameType | None) -> None:
        recorder.close()
        before = previous[signal.Signals(signum)]
        if callable(before):
            before(signum, frame)
        elif before == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    for sig in previous:
        signal.signal(sig, handler)

    def restore() -> None:
        for sig, before in previous.items():
            signal.signal(sig, before)

    return restore
