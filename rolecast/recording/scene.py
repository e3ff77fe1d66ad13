"""What a recording shows, as plain data: colours, message marks, losses, the leader's plan.

Nothing here imports rerun; `rolecast.recording.recorder` turns these into rerun archetypes. Robot
process shells can use these helpers to feed a recorder in team mode, as the bench does.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

from wire.messages import BROADCAST, Ack, Event

if TYPE_CHECKING:
    from agent.engine import RoleEngine
    from netem.net import Netem
    from rolecast.tasks.base import Binding
    from scenarios.schema import Scenario
    from wire.body import Observation
    from wire.messages import PeerMessage
    from world.snapshot import ObjectState

Point = tuple[float, float]
LABEL_GAP_M = 0.35  # labels sit beside their robot or object, not on it
CROWDED_M = 1.2  # closer than this, a robot's label is its id alone
LABEL_NEIGHBOUR_M = 2.0  # robots this close push each other's labels apart
DEFLECTION_M_MAX = 0.10  # the schema's default arm limit
# Role colours shared by recordings and figures; other roles get a stable hashed colour. Dark
# enough for white label text and a white background, and apart in hue: the exchange roles
# (Wait, Accept) are the warm ones, so that a handover stands out from Lead and Follow.
ROLE_COLORS = {
    "Dock": "#8c8c8c",
    "Docked": "#5f5f5f",
    "Lead": "#1f4fd0",
    "Follow": "#0e8f7e",
    "Accept": "#c2185b",
    "Wait": "#e67700",
    "Done": "#5c7f1e",
    "Explore": "#8c8c8c",
    "AttachLead": "#7b2fa8",
    "Attach": "#c2185b",
    "Approach": "#b8860b",
    "Transport": "#1f4fd0",
}
# One colour per robot, the same in every panel (plots, heading, sensing circle); apart from
# the exchange roles' colours, so that a plot line never reads as a role.
ROBOT_COLORS = (
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
    "#1f77b4",
    "#e377c2",
    "#393b79",
)
MESSAGE_COLORS = {
    "offer": 0xF39C12FF,
    "request": 0x8E44ADFF,
    "accept": 0x27AE60FF,
    "confirm": 0x2E86C1FF,
    "grant": 0x1ABC9CFF,
    "pass": 0x95A5A6FF,
    "decline": 0xC0392BFF,
    "docked": 0x16A085FF,
    "ack": 0xD5D8DCFF,
    "loss": 0xE74C3CFF,
}


@dataclass(frozen=True)
class Scene:
    """What a recorder knows of the robots beyond a snapshot (sensing range, arm limit), and
    the task's binding, which says what else to draw (a robot's utility, a leader's plan)."""

    sensing_m: Mapping[int, float] = field(default_factory=dict)
    deflection_m_max: Mapping[int, float] = field(default_factory=dict)
    task: Binding | None = None

    @property
    def has_utility(self) -> bool:
        """True if the task computes a utility to plot."""
        from rolecast.tasks.base import Binding

        return self.task is not None and type(self.task).utility is not Binding.utility

    def utility(self, engine: RoleEngine, obs: Observation | None) -> float | None:
        """The robot's utility μ, if its task has one."""
        return None if self.task is None else self.task.utility(engine, obs)

    def planned_path(self, engine: RoleEngine, obs: Observation | None) -> list[Point] | None:
        """The path the task draws for the robot, if any, as far as the robot can sense: a
        plan is made around the obstacles in sight, and beyond them it is a straight line
        through whatever the robot has not seen yet, which is not where it will go."""
        path = None if self.task is None else self.task.planned_path(engine, obs)
        radius = self.sensing_m.get(engine.robot)
        if not path or obs is None or radius is None:
            return path
        return within((obs.pose[0], obs.pose[1]), radius, path)

    def roles(self) -> tuple[str, ...]:
        """The task's modes (every role a robot can be in), none without a task."""
        return () if self.task is None else tuple(self.task.automaton.build().modes)


def within(center: Point, radius_m: float, path: Sequence[Point]) -> list[Point]:
    """The polyline `path` from its start up to where it first leaves the disc (center,
    radius_m); the whole path if it stays inside, only its start if it starts outside."""
    out = [path[0]]
    if math.dist(path[0], center) > radius_m:
        return out
    for a, b in itertools.pairwise(path):
        if math.dist(b, center) <= radius_m:
            out.append(b)
            continue
        out.append(_exit_point(a, b, center, radius_m))
        break
    return out


def _exit_point(a: Point, b: Point, c: Point, r: float) -> Point:
    """Where segment a→b (a inside the circle, b outside) crosses the circle (c, r)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    fx, fy = a[0] - c[0], a[1] - c[1]
    qa, qb, qc = dx * dx + dy * dy, 2 * (fx * dx + fy * dy), fx * fx + fy * fy - r * r
    t = (-qb + math.sqrt(max(0.0, qb * qb - 4 * qa * qc))) / (2 * qa)
    return (a[0] + t * dx, a[1] + t * dy)


def scene_of(sc: Scenario) -> Scene:
    """The robots' sensing radii and arm limits from a scenario, and its task's binding."""
    from rolecast.tasks.registry import TASKS

    return Scene(
        {r.id: sc.robot_type(r).sensing_radius_m for r in sc.robots},
        {r.id: sc.arm_of(r).deflection_m_max for r in sc.robots},
        TASKS.get(sc.task.kind) if sc.task is not None else None,
    )


def role_color(role: str) -> int:
    """A role's RGBA colour: the figures' colour, else a stable hashed one."""
    if role in ROLE_COLORS:
        return (int(ROLE_COLORS[role].lstrip("#"), 16) << 8) | 0xFF
    digest = hashlib.blake2b(role.encode(), digest_size=3).digest()
    return (int.from_bytes(digest, "big") << 8) | 0xFF


def robot_color(robot: int, alpha: int = 0xFF) -> int:
    """A robot's RGBA colour: the palette's, by id (ids beyond it wrap around)."""
    rgb = int(ROBOT_COLORS[(robot - 1) % len(ROBOT_COLORS)].lstrip("#"), 16)
    return (rgb << 8) | alpha


def label_positions(
    robots: Sequence[tuple[float, float, float]], others: Sequence[Point] = ()
) -> list[Point]:
    """Where each robot's label goes (robots as x, y, radius): beside it, away from the robots
    and the objects (`others`) near it, so that robots gathered at an object do not write
    their labels over each other and the object's."""
    out: list[Point] = []
    for i, (x, y, radius) in enumerate(robots):
        near = [(ox, oy) for j, (ox, oy, _) in enumerate(robots) if j != i] + list(others)
        near = [p for p in near if math.hypot(p[0] - x, p[1] - y) < LABEL_NEIGHBOUR_M]
        dx = x - sum(p[0] for p in near) / len(near) if near else 0.0
        dy = y - sum(p[1] for p in near) / len(near) if near else 0.0
        norm = math.hypot(dx, dy)
        ux, uy = (dx / norm, dy / norm) if norm > 1e-6 else (0.0, -1.0)
        gap = radius + LABEL_GAP_M
        out.append((x + ux * gap, y + uy * gap))
    return out


def label_text(robot: int, role: str, poses: Mapping[int, Point]) -> str:
    """A robot's label: its id and role, or its id alone while another robot is close (the
    body's colour still says the role), so that crowded robots' labels do not overlap."""
    me = poses.get(robot)
    crowded = me is not None and any(
        math.dist(me, p) < CROWDED_M for r, p in poses.items() if r != robot
    )
    return str(robot) if crowded else f"{robot} {role}"


def object_label_at(o: ObjectState) -> Point:
    """Where an object's {k, v} label goes: above it, clear of its outline."""
    return (o.pose[0], o.pose[1] + max(o.size_m) / 2 + LABEL_GAP_M)


def deflection_color(ratio: float) -> tuple[int, int, int]:
    """An arm's colour: green at rest, yellow at half its limit, red at the limit."""
    r = max(0.0, min(1.0, ratio))
    return (round(255 * min(1.0, 2 * r)), round(255 * min(1.0, 2 * (1 - r))), 60)


class Mark(NamedTuple):
    """A message drawn as an arrow from its sender to one receiver."""

    src: int
    dst: int
    label: str

    @property
    def color(self) -> int:
        """The colour of the message's kind."""
        return MESSAGE_COLORS.get(self.label.split(":")[0], 0xFFFFFFFF)

    def text(self) -> str:
        """One line for the message log."""
        return f"{self.src} → {'all' if self.dst == BROADCAST else self.dst}: {self.label}"


def sent_marks(robot: int, outbox: Sequence[PeerMessage], team: Sequence[int]) -> list[Mark]:
    """Every event and ack in an outbox (not state broadcasts); broadcasts fan out to the team."""
    marks: list[Mark] = []
    for msg in outbox:
        if type(msg) is Event:
            reason = msg.data.get("reason")
            label = msg.name if reason is None else f"{msg.name}:{reason}"
            dests = [r for r in team if r != robot] if msg.dest == BROADCAST else [msg.dest]
            marks += [Mark(robot, d, label) for d in dests]
        elif type(msg) is Ack:
            marks.append(Mark(robot, msg.dest, "ack"))
    return marks


def lost_marks(robot: int, lost_from: Sequence[tuple[int, str]]) -> list[Mark]:
    """Arrows from the senders of what robot's links lost: (sender, message kind)."""
    return [Mark(src, robot, f"loss:{kind}") for src, kind in lost_from]


class LossWatch:
    """Which events and acks the lossy links dropped since the last look (state is not shown)."""

    def __init__(self) -> None:
        self._dropped: dict[tuple[int, int, str], int] = {}

    def new_losses(self, netem: Netem) -> dict[int, list[tuple[int, str]]]:
        """By receiver: [(sender, kind)] for every drop since the previous call."""
        out: dict[int, list[tuple[int, str]]] = {}
        for key, counters in netem.counters().items():
            src, dst, kind = key
            if kind == "state":
                continue
            fresh = counters.dropped - self._dropped.get(key, 0)
            if fresh > 0:
                out.setdefault(dst, []).extend([(src, kind)] * fresh)
            self._dropped[key] = counters.dropped
        return out
