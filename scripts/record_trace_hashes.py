"""Re-record tests/data/trace_hashes.json for some scenarios, after a deliberate behaviour change.

    .venv/bin/python scripts/record_trace_hashes.py scenarios/manipulation/comm-failure.toml ...

Each named scenario's rows (seeds, losses, comm modes as already pinned) get the trace hash of
the code as it is; other rows are left alone; the key ``relay`` re-records the relay example's
rows. Say in the commit why the behaviour changed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rolecast.sim.relay_run import RelayConfig
from rolecast.sim.relay_run import run as run_relay
from rolecast.sim.world_run import RunOptions, run_file

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "trace_hashes.json"


def main(keys: list[str]) -> int:
    """Re-record the rows of every scenario in keys; print what changed."""
    hashes = json.loads(DATA.read_text())
    unknown = [k for k in keys if k not in hashes]
    if unknown:
        print(f"error: not a pinned scenario: {', '.join(unknown)}", file=sys.stderr)
        return 2
    for key in keys:
        for row in hashes[key]:
            seed, loss, comm, old = row
            row[3] = _hash(key, int(seed), float(loss), comm)
            if row[3] != old:
                print(f"{key} seed {seed} loss {loss} comm {comm}: changed")
    DATA.write_text(_dump(hashes))
    return 0


def _hash(key: str, seed: int, loss: float, comm: str | None) -> str:
    """The trace hash of one pinned row, run as tests/test_trace_hashes.py runs it."""
    if key == "relay":
        return str(run_relay(RelayConfig(seed=seed, loss_p=loss))[1]["trace_hash"])
    opts = RunOptions(seed=seed, loss_p=loss, comm=comm)
    return str(run_file(ROOT / key, opts).summary["trace_hash"])


def _dump(hashes: dict[str, list[list[object]]]) -> str:
    """The file's layout: a key a line, then a row a line."""
    keys = [
        f" {json.dumps(k)}: [\n" + ",\n".join(f"  {json.dumps(r)}" for r in rows) + "\n ]"
        for k, rows in hashes.items()
    ]
    return "{\n" + ",\n".join(keys) + "\n}\n"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
