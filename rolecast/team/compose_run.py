"""`rolecast compose SCENARIO --up`: the team of a compose file, run start to end.

It builds the image once (``docker-compose build``), runs the world attached with the router
and the robots as its dependencies (``docker-compose run --rm world``), and always takes every
container, network and the run's volumes down again (``docker-compose down``), also on a
failure or Ctrl-C. The exit code is the world's. Each run has its own compose project name, so
runs beside each other do not meet.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from collections.abc import Callable, Mapping
from pathlib import Path

Say = Callable[[str], None]


class ComposeError(Exception):
    """docker-compose is missing, or could not build or start the team (one line)."""


def compose_argv(path: Path, project: str, *args: str) -> list[str]:
    """A docker-compose command line for the compose file at `path`, project `project`."""
    exe = shutil.which("docker-compose")
    if exe is None:
        raise ComposeError(
            "docker-compose is not installed (Debian: apt-get install docker-compose)"
        )
    return [exe, "-f", str(path), "-p", project, *args]


def up(path: Path, project: str, env: Mapping[str, str], say: Say) -> int:
    """Build, run the world (the team comes up as its dependencies), take it all down."""
    full = {**os.environ, **env}
    try:
        say(f"compose: building the image ({path.name})")
        built = subprocess.run(
            compose_argv(path, project, "build", "-q", "router"),
            env=full,
            capture_output=True,
            text=True,
        )
        if built.returncode != 0:
            last = (built.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise ComposeError(f"docker-compose build failed: {last}")
        say("compose: starting the team; the world's output follows")
        run = subprocess.Popen(compose_argv(path, project, "run", "--rm", "-T", "world"), env=full)
        try:
            return run.wait()
        except KeyboardInterrupt:
            run.send_signal(signal.SIGINT)
            run.wait()
            return 130
    finally:
        subprocess.run(
            compose_argv(path, project, "down", "-v", "--remove-orphans", "-t", "5"),
            env=full,
            capture_output=True,
        )
