"""What must hold in every run, whatever the faults (safety), read from the run's trace, task
log and summary; and whether a run that did not complete was excused (liveness).

Safety:

* ``two_leaders`` — never two robots in one exclusive role (manipulation's Lead, patrol's
  Scout) at one sim time (`rolecast.sim.trace.exclusive_overlaps` on the binding's
  ``exclusive``), both of them running: a killed robot holds nothing from its death on (the
  trace, and the summary's ``two_leaders``, leave a dead leader in Lead to the run's end);
* ``two_leaders_paused`` — the same, but one of the two was paused for all of the overlap:
  its frozen state still held the role (and it held it on resuming until its first step);
* ``object_two_leaders`` (``_paused``: one of them paused throughout) — search: never two
  robots leading one object (AttachLead, or carrying it as the leader of its Transport), from
  the task trace;
* ``search_safety`` — search: the binding's own checks (`check_safety`: never more robots on
  an object than it needs, commitments released, each object delivered once);
* ``dropped`` — no grasp broken (the summary's ``dropped``: the world's ``grasp_broken``
  events), i.e. no box dropped;
* ``silent_drop`` — manipulation: at the end, every live robot carrying (Transport, Wait)
  still holds the box, unless a grasp broke (a box let go without a ``grasp_broken`` event).

Liveness is judged by the caller (`rolecast.chaos.case`): a run must complete within its bound
after the last fault healed, unless a kill left fewer robots than the task needs.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from agent.tasks.manipulation.flows import TRANSPORT as CARRY
from agent.tasks.manipulation.flows import WAIT
from agent.tasks.search.flows import LEAD, TRANSPORT
from rolecast.sim.trace import Overlap, exclusive_overlaps
from rolecast.sim.world_run import WorldRun
from rolecast.tasks.registry import binding_for
from rolecast.tasks.search import SearchBinding, SearchLog
from wire.body import NO_OBJECT

SAFETY_KINDS = (
    "two_leaders",
    "two_leaders_paused",
    "object_two_leaders",
    "object_two_leaders_paused",
    "search_safety",
    "dropped",
    "silent_drop",
)
Window = tuple[float, float]


@dataclass(frozen=True)
class Violation:
    """One safety violation: its kind, what happened, and when it began (if known)."""

    kind: str
    detail: str
    t_s: float | None = None


def safety(wr: WorldRun) -> list[Violation]:
    """Every safety violation of a finished run (empty when it was safe)."""
    binding = binding_for(wr.world.scenario)
    pauses = Pauses.of_run(wr)
    found = exclusive(wr, binding.exclusive, pauses)
    if isinstance(binding, SearchBinding):
        found += object_leaders(binding.log_of(wr.world), pauses)
        found += [Violation("search_safety", t, _stamp(t)) for t in wr.summary["safety_violations"]]
    drops = int(wr.summary.get("dropped", 0))
    if drops:
        found.append(Violation("dropped", f"{drops} grasp(s) broken"))
    if binding.name == "manipulation" and not drops:
        found += _silent_drops(wr)
    return found


def _stamp(text: str) -> float | None:
    """The sim time a search safety line starts with ("t=12.3 s: ..."), if it has one."""
    found = re.match(r"t=([0-9.]+) s", text)
    return float(found.group(1)) if found else None


class Pauses:
    """When each robot was paused, on the run's sensing ticks (a pause acts from a tick)."""

    def __init__(self, tick_s: float, windows: Iterable[tuple[int, float, float]] = ()) -> None:
        self.tick_s = tick_s
        self.frozen: dict[int, list[Window]] = defaultdict(list)
        for r, start_s, end_s in windows:
            self.frozen[int(r)].append((self._tick(start_s), self._tick(end_s)))

    @classmethod
    def of_run(cls, wr: WorldRun) -> Pauses:
        """The pauses of a bench run (its summary's ``paused``)."""
        sc = wr.world.scenario
        windows = [(int(r), s, e) for r, s, e, _ in wr.summary.get("paused", [])]
        return cls(sc.dt_s * sc.sense_every_steps, windows)

    def _tick(self, t_s: float) -> float:
        return math.ceil(t_s / self.tick_s - 1e-6) * self.tick_s

    def both_ran(self, span: Window, robots: tuple[int, ...]) -> bool:
        """True if, at some tick of span, none of the robots was paused."""
        windows = [w for r in robots for w in self.frozen.get(r, [])]
        return _uncovered_s(span, windows) >= self.tick_s / 2


def _uncovered_s(span: Window, windows: list[Window]) -> float:
    """How much of span no window covers."""
    start_s, end_s = span
    left, covered = start_s, 0.0
    for a, b in sorted(windows):
        a, b = max(a, left), min(b, end_s)
        if b > a:
            covered += b - a
            left = b
    return max(0.0, end_s - start_s - covered)


def exclusive(wr: WorldRun, modes: tuple[str, ...], pauses: Pauses) -> list[Violation]:
    """Two robots in one exclusive mode: cut at deaths, told apart by whether both ran."""
    trace = wr.bench.trace
    dead = {int(r): float(t) for r, t in wr.summary.get("killed", [])}
    overlaps = exclusive_overlaps(trace.initial, trace.transitions, modes, wr.world.t_s)
    return overlap_violations(overlaps, dead, pauses)


def overlap_violations(
    overlaps: Iterable[Overlap], dead: Mapping[int, float], pauses: Pauses
) -> list[Violation]:
    """The ``two_leaders`` (or ``_paused``) violation of each overlap, each cut at the death
    of a robot in it (`dead`: robot -> sim time of its death)."""
    found = []
    for o in overlaps:
        end_s = min([o.end_s, *(dead[r] for r in o.robots if r in dead)])
        if end_s - o.start_s < pauses.tick_s / 2:
            continue  # a dead robot's last mode, not a role it holds
        a, b = o.robots
        text = f"{o.mode}: robots {a} and {b} over [{o.start_s:.2f}, {end_s:.2f}) s"
        found.append(classify("two_leaders", text, (o.start_s, end_s), o.robots, pauses))
    return found


def classify(
    kind: str, text: str, span: Window, robots: tuple[int, ...], pauses: Pauses
) -> Violation:
    """The violation `kind`, or `kind`_paused when one of the robots was paused throughout."""
    if pauses.both_ran(span, robots):
        return Violation(kind, text, span[0])
    return Violation(f"{kind}_paused", f"{text} (one paused)", span[0])


def _lead_spans(log: SearchLog) -> list[tuple[int, float, float, int]]:
    """Search: (object, start_s, end_s, robot) for every time a robot led an object."""
    spans = []
    leading: dict[int, tuple[int, float]] = {}  # robot -> (object, since)
    for t_s, robot, (mode, obj, leader) in log.roles:
        if robot in leading:
            held, since = leading.pop(robot)
            spans.append((held, since, t_s, robot))
        if obj != NO_OBJECT and (mode == LEAD or (mode == TRANSPORT and leader == robot)):
            leading[robot] = (obj, t_s)
    spans += [(obj, since, log.end_s, r) for r, (obj, since) in leading.items()]
    return sorted(s for s in spans if s[2] > s[1])


def object_leaders(log: SearchLog, pauses: Pauses) -> list[Violation]:
    """Search: every pair of robots that led one object at the same time."""
    spans = _lead_spans(log)
    found = []
    for i, (obj, _, end_s, robot) in enumerate(spans):
        for other_obj, o_start, o_end, other in spans[i + 1 :]:
            if other_obj != obj or o_start >= end_s:
                break
            if other == robot:
                continue
            span = (o_start, min(end_s, o_end))
            when = f"[{span[0]:.2f}, {span[1]:.2f}) s"
            text = f"object {obj}: robots {robot} and {other} lead it over {when}"
            found.append(classify("object_two_leaders", text, span, (robot, other), pauses))
    return found


def _silent_drops(wr: WorldRun) -> list[Violation]:
    dead = {int(r) for r, _ in wr.summary.get("killed", [])}
    obs = wr.world.observe()
    found = []
    for robot, engine in sorted(wr.bench.engines.items()):
        carrying = CARRY in engine.automaton.chain(engine.mode) or engine.mode == WAIT
        if robot in dead or not carrying or robot not in obs:
            continue
        if obs[robot].grasping != engine.params["box"]:
            text = f"robot {robot} ({engine.mode}) holds nothing at the end, no grasp broke"
            found.append(Violation("silent_drop", text, wr.world.t_s))
    return found


def survivors(wr: WorldRun) -> int:
    """Robots alive at the end."""
    return len(wr.world.scenario.robots) - len(wr.summary.get("killed", []))


def needed(wr: WorldRun) -> int:
    """Robots the task needs: the most any object needs (at least one)."""
    return max([1, *(o.k for o in wr.world.scenario.objects)])
