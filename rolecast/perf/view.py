"""`rolecast bench view`: how long recordings take to open in rerun's web viewer, and the floor.

Theory of operation
-------------------
Opening a recording is timed as `rolecast snapshot` times it: from starting headless Chromium
to the viewer holding the whole recording (`rolecast.recording.snapshot`). Most of that is the
browser's and the viewer's own start under software rendering, which no recording can avoid
and which differs by machine, so the floor is measured in the same run: a recording of one
point at two sim times (`recorder.write_floor`). Each repeat opens the floor, then every
recording, in turn; the figures are the medians over the repeats, and each recording's time
over the floor, the median of its repeat-by-repeat differences.
"""

from __future__ import annotations

import statistics
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def measure(recordings: Sequence[Path], repeat: int, say: Callable[[str], None]) -> dict[str, Any]:
    """Open the floor and each recording `repeat` times, interleaved; medians and ratios."""
    from rolecast.recording.recorder import write_floor
    from rolecast.recording.snapshot import snapshot

    with tempfile.TemporaryDirectory(prefix="rolecast-bench-view-") as tmp:
        floor = write_floor(Path(tmp) / "floor.rrd")
        shot = Path(tmp) / "shot.png"
        times: dict[str, list[float]] = {"floor": []} | {str(p): [] for p in recordings}
        for i in range(repeat):
            for name, path in [("floor", floor), *((str(p), p) for p in recordings)]:
                load_s = snapshot(path, [(0.0, shot)]).load_s
                times[name].append(load_s)
                say(f"repeat {i + 1}/{repeat}: {Path(name).name} opened in {load_s:.1f} s")
    floor_s = times["floor"]
    rows = {}
    for name, ts in times.items():
        if name == "floor":
            continue
        pairs = list(zip(ts, floor_s, strict=True))
        rows[name] = {
            "size_mb": round(Path(name).stat().st_size / 1e6, 2),
            "load_s": round(statistics.median(ts), 2),
            "over_floor_s": round(statistics.median(t - f for t, f in pairs), 2),
            "ratio": round(statistics.median(t / f for t, f in pairs), 2),
            "runs_s": [round(t, 2) for t in ts],
        }
    return {
        "repeat": repeat,
        "floor_load_s": round(statistics.median(floor_s), 2),
        "floor_runs_s": [round(t, 2) for t in floor_s],
        "recordings": rows,
    }


def report(r: dict[str, Any]) -> str:
    """The figures as lines."""
    lines = [
        f"view bench: {r['repeat']} repeat(s), each opening the floor then every recording",
        f"  floor (one point at two times): {r['floor_load_s']:.1f} s "
        f"(runs {', '.join(f'{t:.1f}' for t in r['floor_runs_s'])})",
    ]
    for name, row in r["recordings"].items():
        lines.append(
            f"  {name} ({row['size_mb']:.1f} MB): {row['load_s']:.1f} s, "
            f"{row['over_floor_s']:+.1f} s over the floor ({row['ratio']:.2f}x)"
        )
    return "\n".join(lines)
