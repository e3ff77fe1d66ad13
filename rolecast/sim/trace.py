"""A run's trace: every transition and engine event, its hash, and the safety checks on it."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from agent.automaton.model import EdgeKind
from agent.engine import EngineEvent, Transition


@dataclass
class Trace:
    """Everything a run recorded, in the order it happened."""

    initial: dict[int, str] = field(default_factory=dict)
    transitions: list[Transition] = field(default_factory=list)
    events: list[EngineEvent] = field(default_factory=list)

    def role_changes(self) -> list[list[object]]:
        """[t_s, robot, from, to] for every mode-changing transition."""
        return [
            [round(t.t_s, 6), t.robot, t.source, t.target]
            for t in self.transitions
            if t.source != t.target
        ]

    def digest(self) -> str:
        """A hash that two runs share only if they took the same transitions and events."""
        h = hashlib.sha256()
        for robot, mode in sorted(self.initial.items()):
            h.update(f"init {robot} {mode}\n".encode())
        for t in self.transitions:
            h.update(
                f"{t.t_s!r} {t.robot} {t.source} {t.target} {t.kind.value} {t.reason}\n".encode()
            )
        for e in self.events:
            h.update(f"{e.t_s!r} {e.robot} {e.kind} {e.detail}\n".encode())
        return h.hexdigest()


LOST = "Lost"  # a robot whose process died, from its death
SILENT = "Silent"  # a robot that steps no more, once its lease on an exclusive mode ended


def fall_silent(trace: Trace, robot: int, at_s: float) -> None:
    """Record that `robot`, stepped no more, left its last mode for "Silent" at at_s (its
    lease's end), unless it moved on by itself after at_s or was already lost or silent."""
    if any(t.robot == robot and t.t_s > at_s for t in trace.transitions):
        return
    mode = trace.initial.get(robot, SILENT)
    for t in trace.transitions:
        if t.robot == robot:
            mode = t.target
    if mode in (SILENT, LOST):
        return
    quiet = Transition(at_s, robot, mode, SILENT, EdgeKind.REALLOCATION, "lease ended")
    trace.transitions.append(quiet)
    trace.transitions.sort(key=lambda t: (t.t_s, t.robot))  # stable: keeps each robot's order


@dataclass(frozen=True, slots=True)
class Overlap:
    """Two robots in the same exclusive mode over [start_s, end_s)."""

    mode: str
    robots: tuple[int, int]
    start_s: float
    end_s: float


def intervals(
    initial: Mapping[int, str], transitions: Iterable[Transition], end_s: float
) -> dict[int, list[tuple[str, float, float]]]:
    """Each robot's (mode, start_s, end_s) intervals, from its initial mode to end_s."""
    current = {robot: (mode, 0.0) for robot, mode in initial.items()}
    out: dict[int, list[tuple[str, float, float]]] = {robot: [] for robot in initial}
    for t in transitions:
        if t.source == t.target:
            continue
        mode, since = current[t.robot]
        out[t.robot].append((mode, since, t.t_s))
        current[t.robot] = (t.target, t.t_s)
    for robot, (mode, since) in current.items():
        out[robot].append((mode, since, max(end_s, since)))
    return out


def exclusive_overlaps(
    initial: Mapping[int, str],
    transitions: Sequence[Transition],
    exclusive: Iterable[str],
    end_s: float,
) -> list[Overlap]:
    """Every pair of robots in one exclusive mode at the same sim time (empty when safe)."""
    wanted = set(exclusive)
    spans = [
        (mode, start, end, robot)
        for robot, rows in intervals(initial, transitions, end_s).items()
        for mode, start, end in rows
        if mode in wanted and end > start
    ]
    spans.sort(key=lambda s: (s[0], s[1], s[3]))
    found: list[Overlap] = []
    for i, (mode, _start, end, robot) in enumerate(spans):
        for other_mode, o_start, o_end, other in spans[i + 1 :]:
            if other_mode != mode or o_start >= end:
                break
            found.append(Overlap(mode, (robot, other), o_start, min(end, o_end)))
    return found
