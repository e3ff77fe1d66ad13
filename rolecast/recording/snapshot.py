"""Screenshots of a recording as a user sees it: rerun's web viewer in headless Chromium.

Theory of operation
-------------------
`snapshot(rrd, [(t_s, png), ...])` starts ``rerun --serve-web`` on two free loopback ports
(the web viewer's page and its gRPC proxy), sends the recording into the proxy (a rerun
server that reads a file itself keeps a core busy for as long as it runs), and runs
``tools/browser/snapshot.mjs`` under Node: playwright-core drives the system's Chromium
(never a browser of its own), waits until the viewer holds the whole recording, moves the
time cursor to each time and takes a screenshot. Every process it starts (the rerun server,
node, and node's Chromium) is ended when it returns, raises, or is interrupted: each runs in
its own process group, and the whole group is ended.

Nothing here imports rerun; sending the file goes through `rolecast.recording.recorder`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from rolecast.recording.tools import RecordingError, rerun_binary

CHROMIUM = Path("/usr/bin/chromium")
BROWSER_DIR = Path(__file__).resolve().parents[2] / "tools" / "browser"
SCRIPT = BROWSER_DIR / "snapshot.mjs"
# Without the background-networking flags Chromium phones home at start-up, and on a closed
# network those connections are refused; --user-data-dir is a fresh one from the script.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
WIDTH_PX, HEIGHT_PX = 1280, 720
TIMELINE = "sim_time"
SERVER_START_S = 10.0
END_S = 5.0


@dataclass(frozen=True)
class Shot:
    """One screenshot taken: the time asked for, where the cursor was, the file."""

    t_s: float
    cursor_s: float | None
    path: Path


@dataclass(frozen=True)
class Snapshots:
    """What the viewer showed: how long the recording took to load, its id, the end of its
    timeline, where the time cursor was once it had loaded, the shots."""

    load_s: float
    store_id: str
    end_s: float | None
    opened_at_s: float | None
    shots: tuple[Shot, ...]


def browser_problem() -> str | None:
    """Why screenshots cannot be taken here (no Chromium, Node or playwright-core), or None."""
    if not CHROMIUM.exists():
        return f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    if shutil.which("node") is None:
        return "no Node.js (node) on PATH"
    if not (BROWSER_DIR / "node_modules" / "playwright-core").is_dir():
        return f"no playwright-core in {BROWSER_DIR} (npm ci there)"
    if rerun_binary() is None:
        return "no rerun binary (pip install 'rolecast[record]')"
    return None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
        return True
    return False


def _end(proc: subprocess.Popen[bytes]) -> None:
    """End a process started in its own group, and everything it started."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=END_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)  # children left behind by a leader that exited


@contextlib.contextmanager
def serving(rrd: Path) -> Iterator[str]:
    """A rerun web viewer on loopback that holds `rrd`; yields the viewer page's URL."""
    from rolecast.recording.recorder import send_file

    binary = rerun_binary()
    if binary is None:
        raise RecordingError("no rerun binary (pip install 'rolecast[record]')")
    grpc, web = free_port(), free_port()
    cmd = [str(binary), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc)]
    cmd += ["--web-viewer-port", str(web)]
    server = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + SERVER_START_S
        while not (_listening(grpc) and _listening(web)):
            if server.poll() is not None or time.monotonic() > deadline:
                raise RecordingError("the rerun web viewer did not start")
            time.sleep(0.05)
        proxy = f"rerun+http://127.0.0.1:{grpc}/proxy"
        send_file(rrd, proxy)
        yield f"http://127.0.0.1:{web}/?url={quote(proxy, safe='')}&hide_welcome_screen"
    finally:
        _end(server)


def _browse(job: dict[str, object], timeout_s: float) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="rolecast-snapshot-") as tmp:
        path = Path(tmp) / "job.json"
        path.write_text(json.dumps(job))
        node = subprocess.Popen(
            ["node", str(SCRIPT), str(path)],
            cwd=BROWSER_DIR,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        try:
            out, err = node.communicate(timeout=timeout_s + END_S)
        except subprocess.TimeoutExpired:
            raise RecordingError(f"the browser took over {timeout_s:g} s") from None
        finally:
            _end(node)
    lines = out.decode(errors="replace").strip().splitlines()
    if not lines:
        tail = (err.decode(errors="replace").strip().splitlines() or ["no output"])[-1]
        raise RecordingError(f"the browser failed: {tail}")
    result: dict[str, object] = json.loads(lines[-1])
    if not result.get("ok"):
        raise RecordingError(f"the browser failed: {result.get('error')}")
    return result


def snapshot(
    rrd: Path,
    shots: Sequence[tuple[float, Path]],
    *,
    size_px: tuple[int, int] = (WIDTH_PX, HEIGHT_PX),
    timeout_s: float = 120.0,
) -> Snapshots:
    """Screenshots of `rrd` in the web viewer, one per (sim time, PNG path)."""
    problem = browser_problem()
    if problem is not None:
        raise RecordingError(problem)
    if not rrd.is_file():
        raise RecordingError(f"{rrd}: no such recording")
    for _, png in shots:
        png.parent.mkdir(parents=True, exist_ok=True)
    with serving(rrd) as page:
        job: dict[str, object] = {
            "page": page,
            "chromium": str(CHROMIUM),
            "flags": list(CHROMIUM_FLAGS),
            "width": size_px[0],
            "height": size_px[1],
            "timeline": TIMELINE,
            "timeout_s": timeout_s,
            "shots": [{"t_s": t, "out": str(png.resolve())} for t, png in shots],
        }
        result = _browse(job, timeout_s)
    return _snapshots(result)


def _snapshots(result: dict[str, object]) -> Snapshots:
    recording = result["recording"]
    assert isinstance(recording, dict)
    ends = [t["end"] for t in recording["timelines"] if t["name"] == TIMELINE]
    raw = result["shots"]
    assert isinstance(raw, list)
    shots = tuple(Shot(float(s["t_s"]), s["cursor_s"], Path(s["out"])) for s in raw)
    load_s = result["load_s"]
    assert isinstance(load_s, int | float)
    end_s = None if not ends or ends[0] is None else ends[0] / 1e9
    cursor = recording.get("cursor") or {}
    opened = cursor.get("time") if cursor.get("timeline") == TIMELINE else None
    opened_s = None if opened is None else opened / 1e9
    return Snapshots(float(load_s), str(recording["store_id"]), end_s, opened_s, shots)
