"""The lean robot process: ``python -m agent LAUNCH_FILE``.

``rolecast robot`` parses its command line, resolves the scenario and builds everything a
robot needs as plain data (a ``RobotLaunch``: the shell's settings, the Zenoh settings, the
engine's spec, the lossy-link layer's configuration and seed). It writes that to a private
file and replaces itself (``exec``, same pid) with this module, which reads and deletes the
file and runs the robot. So a running robot process holds only the role engine, the shell,
the lossy-link layer and Zenoh in memory: no scenario loader, pydantic, numpy, physics or
command-line framework (about 20 MB less per robot than the process that resolved it), and
not Python's ssl module either (``agent.__main__``).

Errors a user can cause print one line, as the other commands do, and exit 2 (a Zenoh config
file Zenoh rejects) or 1 (an endpoint in use, no router to connect to).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path

from agent.process import RobotConfig, run_robot
from agent.spec import EngineSpec
from netem.faults import NetemConfig
from netem.net import Netem
from wire.zenoh_bus import ZenohOpenError, ZenohSettings, robot_runtime

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(message)s"
EXIT_FAILED, EXIT_BAD_INPUT = 1, 2


@dataclass(frozen=True)
class RobotLaunch:
    """Everything one robot process runs with."""

    cfg: RobotConfig
    settings: ZenohSettings
    engine: EngineSpec
    netem: NetemConfig
    netem_seed: int
    log_level: int = logging.WARNING


def configure_logging(level: int) -> None:
    """One line per log record on stderr, with the wall time."""
    logging.basicConfig(level=level, format=LOG_FORMAT, datefmt="%X")


def run(launch: RobotLaunch) -> int:
    """Run the robot to the end; its exit code."""
    netem = Netem(launch.netem, launch.netem_seed)
    engine = launch.engine.build()
    # What exists now lives as long as the process: keep it out of the collector's full
    # passes, which otherwise stall a step for milliseconds now and then.
    gc.freeze()
    robot_runtime()
    return asyncio.run(run_robot(launch.settings, launch.cfg, engine, netem))


def write_launch(launch: RobotLaunch, directory: str | None = None) -> Path:
    """The launch in a new file only this user can read."""
    fd, name = _mkstemp(directory)
    with os.fdopen(fd, "wb") as f:
        pickle.dump(launch, f, protocol=pickle.HIGHEST_PROTOCOL)
    return Path(name)


def _mkstemp(directory: str | None) -> tuple[int, str]:
    import tempfile

    return tempfile.mkstemp(prefix="rolecast-robot-", suffix=".launch", dir=directory)


def exec_robot(launch: RobotLaunch) -> None:
    """Replace this process with the lean robot process running `launch` (never returns)."""
    path = write_launch(launch)
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execv(sys.executable, [sys.executable, "-m", "agent", str(path)])
    except OSError:
        path.unlink(missing_ok=True)
        raise


def main(argv: list[str]) -> int:
    """Read the launch file named in argv (and delete it), run the robot; the exit code."""
    if len(argv) != 1:
        print("usage: python -m agent LAUNCH_FILE (written by `rolecast robot`)", file=sys.stderr)
        return EXIT_BAD_INPUT
    path = Path(argv[0])
    try:
        with path.open("rb") as f:
            launch = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError) as exc:
        print(f"error: cannot read the robot's launch file {path}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        with contextlib.suppress(OSError):  # a directory, say: the error above says so
            path.unlink(missing_ok=True)
    if type(launch) is not RobotLaunch:
        print(f"error: {path} is not a robot launch file", file=sys.stderr)
        return EXIT_BAD_INPUT
    configure_logging(launch.log_level)
    try:
        return run(launch)
    except ValueError as exc:  # a Zenoh config file Zenoh rejects, say
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ZenohOpenError, TimeoutError, RuntimeError) as exc:
        print(f"error: {exc or type(exc).__name__}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_FAILED
