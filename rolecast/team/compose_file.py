"""A docker compose file for a scenario's team: a Zenoh router, the world, one robot each.

`rolecast compose SCENARIO` writes it (``docker-compose.yml`` at the top of the project is its
output for the default scenario, kept in step by a test). Every service runs the one image,
built once, by the router's service (the first to start); the others name it. The world
waits for the scenario's robots and prints the run's summary last; started with
``docker-compose run --rm world`` it is the only service attached, the router and the robots
come up as its dependencies, a robot container that dies is reported by the world and the team
goes on (as with ``rolecast team up``), and the exit code is the world's (0: completed).

A scenario inside the project's ``scenarios/`` is read from the image; any other is mounted
read-only from its directory. The run's settings come from the environment when the file is
used (``SEED``, ``LOSS``, ``LOSS_KINDS``, ``RTF``; ``ROLECAST_KEYS`` for a secured team,
``RERUN_URL`` to stream to a viewer, ``BASE`` to build on a local base image).
Written for the compose file format 3.9 as Debian's docker-compose 1.29 reads it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

IMAGE = "rolecast:latest"
IN_IMAGE = Path("/app")  # the project's directory in the image (the Dockerfile's WORKDIR)
MOUNTED = Path("/scenario")  # where a scenario from elsewhere is mounted
ROUTER_PORT = 7447


def scenario_in_image(scenario: Path, project: Path) -> tuple[str, str | None]:
    """The scenario's path in the containers, and the host directory to mount (None: the
    scenario is part of the image)."""
    path = scenario.resolve()
    shipped = (project / "scenarios").resolve()
    if path.is_relative_to(shipped):
        return path.relative_to(project.resolve()).as_posix(), None
    return (MOUNTED / path.name).as_posix(), path.parent.as_posix()


def compose_text(
    scenario: Path, ids: Sequence[int], project: Path, *, context: str = ".", command: str = ""
) -> str:
    """The compose file of `scenario`'s team (robot `ids`), as text; `context` is the project's
    directory as the file's location sees it (the image's build context)."""
    path, mount = scenario_in_image(scenario, project)
    run = ["--rtf=${RTF:-1}", "--seed=${SEED:-1}", "--loss=${LOSS:-0}"]
    run += ["--loss-kinds=${LOSS_KINDS:-events,acks}"]
    client = ["--mode=client", f"--connect=tcp/router:{ROUTER_PORT}"]
    robots = ",".join(str(i) for i in ids)
    lines = _header(scenario, ids, command) + _common(mount)
    lines += ["services:"]
    router = ["router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}"]
    expose = ["    expose:", f'      - "{ROUTER_PORT}"']
    lines += _service("router", router, build=context, after=(), extra=expose)
    for robot in ids:
        argv = ["robot", f"--id={robot}", path, *client, *run]
        lines += _service(f"robot{robot}", argv, after=("router",))
    world = ["world", path, *client, *run, f"--robots={robots}"]
    lines += _service("world", world, after=("router", *(f"robot{r}" for r in ids)))
    lines += _viewer(context)
    return "\n".join(lines) + "\n"


def _header(scenario: Path, ids: Sequence[int], command: str) -> list[str]:
    made = command or f"rolecast compose {scenario.as_posix()}"
    team = ", ".join(str(i) for i in ids)
    return [
        f"# The team of {scenario.name} in docker compose (robots {team}): a Zenoh router, the",
        "# world and one service per robot, all clients of the router. Written by",
        f"#   {made}",
        "# Run it (the image is built once; the world's summary comes last, its exit code is",
        "# the run's; a robot container that dies is reported and the team goes on):",
        "#   docker-compose build && docker-compose run --rm world; docker-compose down",
        "# Settings: SEED, LOSS, LOSS_KINDS (events,acks,states), RTF; BASE=IMAGE builds on a",
        "# local base image (scripts/docker-base.sh makes one from Debian's packages).",
        "# A secured team: rolecast team keys SCENARIO --out keys, then ROLECAST_KEYS=/keys.",
        "# Live view: EXTRAS=record RERUN_URL=rerun+http://viewer:9876/proxy, with",
        "#   docker-compose --profile viewer up -d viewer   (http://127.0.0.1:9090)",
        'version: "3.9"',
        "",
    ]


def _common(mount: str | None) -> list[str]:
    lines = [
        "x-rolecast: &rolecast",
        f"  image: {IMAGE}",
        "  environment:",
        "    ZENOH_CONFIG: ${ZENOH_CONFIG:-}",
        "    ROLECAST_KEYS: ${ROLECAST_KEYS:-}",
        "    ROLECAST_AUTH: ${ROLECAST_AUTH:-tls}",
        "    ROLECAST_RERUN_URL: ${RERUN_URL:-}",
        "  volumes:",
        "    - ${KEYS_DIR:-./keys}:/keys:ro",
    ]
    if mount is not None:
        lines.append(f"    - {json.dumps(mount + ':' + MOUNTED.as_posix() + ':ro')}")
    return [*lines, "  init: true", "  stop_grace_period: 5s", ""]


def _service(
    name: str,
    argv: Sequence[str],
    *,
    after: Sequence[str],
    build: str | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    lines = [f"  {name}:", "    <<: *rolecast"]
    if build is not None:
        lines += _build(build)
    if after:
        lines += ["    depends_on:", *(f"      - {d}" for d in after)]
    lines += ["    command:", *(f"      - {json.dumps(a)}" for a in argv)]
    return [*lines, *extra, ""]


def _build(context: str, extras: str = "${EXTRAS:-}") -> list[str]:
    return [
        "    build:",
        f"      context: {json.dumps(context)}",
        "      args:",
        "        BASE: ${BASE:-python:3.11-slim}",
        f"        EXTRAS: {extras}",
    ]


def _viewer(context: str) -> list[str]:
    return [
        "  viewer:",
        "    image: rolecast-viewer:latest",
        *_build(context, "record"),
        '    profiles: ["viewer"]',
        '    entrypoint: ["rerun"]',
        '    command: ["--serve-web", "--web-viewer-port", "9090", "--bind", "0.0.0.0"]',
        "    ports:",
        '      - "127.0.0.1:9090:9090"',
        '      - "127.0.0.1:9876:9876"',
    ]
