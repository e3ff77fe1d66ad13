"""Teams in docker compose on a real Docker engine (`rolecast compose`, docker-compose 1.29).

The image is built on a base made from Debian's packages (`scripts/docker-base.sh`), as on a
machine with no image registry. Every container, network and volume a test makes it takes down
again (each run has its own compose project). Without a usable engine every test fails with
one line saying why (`.ci/run` starts `dockerd` when none runs).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
COMM = REPO / "scenarios/manipulation/comm-failure.toml"  # two robots
FOUR = REPO / "scenarios/manipulation/leadership-request.toml"  # four robots, the box needs two
BASE = "rolecast-base:bookworm"

pytestmark = pytest.mark.slow


def _engine_problem() -> str | None:
    if shutil.which("docker") is None or shutil.which("docker-compose") is None:
        return "docker or docker-compose is not installed"
    info = subprocess.run(["docker", "info"], capture_output=True, text=True, timeout=60)
    if info.returncode != 0:
        return "no Docker engine answers (dockerd is not running; .ci/run starts it as root)"
    return None


@pytest.fixture(scope="module")
def base() -> str:
    problem = _engine_problem()
    if problem is not None:
        pytest.fail(f"the Docker tests need a Docker engine: {problem}", pytrace=False)
    have = subprocess.run(["docker", "image", "inspect", BASE], capture_output=True, timeout=60)
    if have.returncode != 0:
        made = subprocess.run(
            [str(REPO / "scripts/docker-base.sh"), BASE],
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert made.returncode == 0, made.stderr
    return BASE


def rolecast(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "rolecast.cli", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=REPO)


def _bench_hash(scenario: Path, seed: int) -> str:
    out = rolecast("run", str(scenario), "--seed", str(seed), "--json")
    assert out.returncode == 0, out.stderr
    return str(json.loads(out.stdout)["trace_hash"])


def _leftovers(project: str) -> list[str]:
    ps = subprocess.run(
        ["docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={project}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    nets = subprocess.run(
        ["docker", "network", "ls", "-q", "--filter", f"name={project}_"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return ps.stdout.split() + nets.stdout.split()


class Compose:
    """A compose file of `rolecast compose` and its project, taken down at the end."""

    def __init__(self, path: Path, project: str) -> None:
        self.path, self.project = path, project
        self.env = {**os.environ, "RTF": "4", "BASE": BASE}

    def argv(self, *args: str) -> list[str]:
        return ["docker-compose", "-f", str(self.path), "-p", self.project, *args]

    def run(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            self.argv(*args), capture_output=True, text=True, timeout=timeout, env=self.env
        )

    def down(self) -> None:
        self.run("down", "-v", "--remove-orphans", "-t", "2")


@pytest.fixture
def compose(base: str, tmp_path: Path) -> Iterator[Compose]:
    made: list[Compose] = []

    def make(scenario: Path) -> Compose:
        path = tmp_path / f"{scenario.stem}.yml"
        out = rolecast("compose", str(scenario), "--out", str(path))
        assert out.returncode == 0, out.stderr
        c = Compose(path, f"rctest{os.getpid()}{len(made)}")
        made.append(c)
        built = c.run("build", "-q", "router", timeout=900)
        assert built.returncode == 0, built.stderr
        return c

    yield make  # type: ignore[misc]
    for c in made:
        c.down()
        assert _leftovers(c.project) == []


def test_the_default_team_runs_in_compose_as_in_bench_mode(base: str) -> None:
    project = f"rctest{os.getpid()}up"
    out = rolecast("compose", str(COMM), "--up", "--base", base, "--rtf", "4", "--project", project)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [line for line in out.stdout.splitlines() if line.strip()]
    assert lines[-1].startswith("trace_hash=")  # the world's summary comes last
    assert lines[-1] == f"trace_hash={_bench_hash(COMM, 1)}"
    assert "completed=True" in out.stdout
    assert _leftovers(project) == []  # --up took it all down


def test_a_four_robot_team_completes_and_a_dead_robot_is_reported(compose) -> None:  # type: ignore[no-untyped-def]
    c = compose(FOUR)
    up = c.run("up", "-d", "router", "robot1", "robot2", "robot3", "robot4")
    assert up.returncode == 0, up.stderr
    world = subprocess.Popen(
        c.argv("run", "--rm", "-T", "--no-deps", "world"),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=c.env,
    )
    try:
        time.sleep(8.0)  # the run has begun (the world waits for all four first), not ended
        killed = c.run("kill", "robot4")
        assert killed.returncode == 0, killed.stderr
        stdout, stderr = world.communicate(timeout=240)
    finally:
        if world.poll() is None:
            world.kill()
            world.communicate()
    assert "robot 4 has gone" in stderr, stderr[-3000:]
    lines = [line for line in stdout.splitlines() if line.strip()]
    assert lines and lines[-1].startswith("trace_hash="), stdout[-2000:]
    assert "completed=True" in stdout and world.returncode == 0, stdout[-2000:]


def test_a_second_process_with_a_robots_id_is_refused(compose) -> None:  # type: ignore[no-untyped-def]
    c = compose(COMM)
    up = c.run("up", "-d", "router", "robot1")
    assert up.returncode == 0, up.stderr
    time.sleep(3.0)  # robot 1 has joined
    second = c.run("run", "--rm", "-T", "--no-deps", "robot1", timeout=120)
    assert second.returncode == 2, (second.stdout, second.stderr)
    said = second.stdout + second.stderr
    assert "another process already runs robot 1" in said, said
    still = c.run("ps", "-q", "robot1")
    running = subprocess.run(
        ["docker", "inspect", "-f", "{{.State.Running}}", *still.stdout.split()],
        capture_output=True,
        text=True,
    )
    assert running.stdout.split() == ["true"]  # the first one goes on


def test_a_secured_team_runs_in_compose_with_its_keys_mounted(compose, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    keys = rolecast("team", "keys", str(COMM), "--out", str(tmp_path / "keys"))
    assert keys.returncode == 0, keys.stderr
    c = compose(COMM)  # its file is in tmp_path: ./keys is mounted at /keys
    c.env["ROLECAST_KEYS"] = "/keys"
    world = c.run("run", "--rm", "-T", "world", timeout=240)
    assert world.returncode == 0, world.stderr[-3000:]
    assert world.stdout.strip().splitlines()[-1] == f"trace_hash={_bench_hash(COMM, 1)}"
    assert "team is open" not in world.stderr  # the open-team warning is for open teams
    router = c.run("logs", "router")
    assert "listening on tls/0.0.0.0:7447" in router.stdout, router.stdout
