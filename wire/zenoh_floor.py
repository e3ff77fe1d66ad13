"""A bare Zenoh peer: what the middleware alone does on this machine, for the team benchmark.

``python -m wire.zenoh_floor --index I --peers N --connect E ... --out FILE`` joins a mesh of
N such peers with the team's own Zenoh configuration (``make_config``: explicit endpoints on
127.0.0.1, no multicast scouting, gossip on). From the wall time ``--start`` (the mesh forms
before it) it publishes a payload of ``--size`` bytes every ``--period`` seconds of wall time
at its own phase (peer I at I/N of the period) with the periodic lane's settings (congestion
control DROP, priority DATA), and stamps every peer's payload on arrival in Zenoh's subscriber
callback, as the robot shell's latency probe does. No codec, no inbox, no event loop, no role
engine: the floor under the team's figures. It writes its one-way latencies (seconds) and its
CPU and memory as JSON to FILE.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":  # a bare peer stands in for a robot: as lean (see ``agent.__main__``)
    sys.modules.setdefault("ssl", None)  # type: ignore[arg-type]

import argparse
import json
import struct
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from wire.team import usage
from wire.zenoh_bus import ZenohSettings, make_config, robot_runtime

KEY = "rc/floor/beat/"
STAMP = struct.Struct("<d")


def run(args: argparse.Namespace) -> None:
    """Join the mesh, beat for args.seconds, write what was measured to args.out."""
    settings = ZenohSettings(listen=tuple(args.listen), connect=tuple(args.connect))
    robot_runtime()  # a bare peer stands in for a robot: the same runtime
    session = zenoh.open(make_config(settings))
    mine = f"{KEY}{args.index}"
    latencies: list[float] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:  # Zenoh's callback thread
        arrived_s = time.time()
        if str(sample.key_expr) == mine:
            return
        (sent_s,) = STAMP.unpack_from(sample.payload.to_bytes())
        with lock:
            latencies.append(arrived_s - sent_s)

    subscriber = session.declare_subscriber(KEY + "*", on_sample)
    publisher = session.declare_publisher(
        mine, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA
    )
    time.sleep(max(0.0, args.start - time.time()))  # the mesh forms meanwhile
    cpu0_s, wall0_s = time.process_time(), time.monotonic()
    start_s = wall0_s + args.period * args.index / args.peers
    padding = b"\0" * max(0, args.size - STAMP.size)
    beat = 0
    while (due_s := start_s + beat * args.period) < wall0_s + args.seconds:
        time.sleep(max(0.0, due_s - time.monotonic()))
        publisher.put(STAMP.pack(time.time()) + padding)
        beat += 1
    time.sleep(args.period)  # the last beats of the others
    figures = usage(cpu0_s, wall0_s)
    with lock:
        measured = list(latencies)
    Path(args.out).write_text(json.dumps({"latency_s": measured, "beats": beat, **figures}))
    # zenoh's stubs leave these two unannotated; called through Any for mypy's strict mode.
    undeclare: Any = subscriber.undeclare
    undeclare()
    close: Any = session.close
    close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m wire.zenoh_floor", description=__doc__)
    parser.add_argument("--index", type=int, required=True)
    parser.add_argument("--peers", type=int, required=True)
    parser.add_argument("--listen", action="append", default=[])
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--period", type=float, required=True, help="wall s between beats")
    parser.add_argument("--start", type=float, required=True, help="wall clock (epoch s)")
    parser.add_argument("--seconds", type=float, required=True, help="wall s of beating")
    parser.add_argument("--size", type=int, default=64, help="payload bytes")
    parser.add_argument("--out", required=True)
    run(parser.parse_args(argv))


if __name__ == "__main__":
    main()
