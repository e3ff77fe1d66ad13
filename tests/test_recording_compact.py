"""Recordings are compacted when a run ends, so that they open fast: a recorded search run
holds at most twice the chunks rerun's own lower bound says it needs."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from rolecast.recording.recorder import Sinks, recording, rerun_binary
from rolecast.sim.world_run import RunOptions, run
from scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEARCH = ROOT / "scenarios" / "search" / "small.toml"


def chunk_counts(rrd: Path) -> tuple[int, int]:
    """(theoretical lower bound, effective) chunk counts, as `rerun rrd stats` reports them."""
    binary = rerun_binary()
    assert binary is not None
    cmd = [str(binary), "rrd", "stats", str(rrd)]
    text = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=True).stdout
    number = r"([\d\s]+?) chunks"
    bound = re.search(r"theoretical lower bound:\s*" + number, text)
    effective = re.search(r"effective:\s*" + number, text)
    assert bound and effective, text[-800:]
    return int(re.sub(r"\s", "", bound[1])), int(re.sub(r"\s", "", effective[1]))


def test_a_recorded_search_run_has_at_most_twice_the_chunk_lower_bound(tmp_path: Path) -> None:
    rrd = tmp_path / "search.rrd"
    sc = load_scenario(SEARCH)
    with recording(Sinks(path=rrd), sc) as rec:
        run(sc, RunOptions(seed=1, duration_s_max=60.0), recorder=rec)
    bound, effective = chunk_counts(rrd)
    assert bound > 0
    assert effective <= 2 * bound, (effective, bound)
