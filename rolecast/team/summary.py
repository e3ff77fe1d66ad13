"""Team mode's summary: the robots' reports turned into the same JSON as ``rolecast run``.

Each robot reports its transitions and engine events as they happen and its counters at the
end (``agent.process``); the world collects them (``world.process``). Merging every robot's
reports by (sim time, robot id, report number) gives the order bench mode records them in
(each tick, robots in id order), so the trace, its safety checks and its hash are computed by
the same code as in bench mode. The task's own figures come from its binding's ``summary``,
given replica engines (built from the scenario, never stepped) that carry the counters each
robot reported at the end.

*The mirror.* The world's hooks (the binding's ``on_tick``, ``summary``) read the replicas'
modes and the variables the binding names in ``mirrored``, as bench mode's read the real
engines. Each robot reports those (``wire.team.REPORT_STATE``, the whole mirrored state in
each report) after every step that changed them, before its command; the collector sets them
on the robot's replica as they arrive (``RoleEngine.mirror``). It applies a report only if its
number is higher than the last applied one, so a report that arrives late (resent, say) or
twice never takes a replica back to an older state, and it ignores a malformed one (counted;
the summary's ``team.mirror`` gives each replica's final mode and the reports applied and
rejected). The world's tick hook runs when it publishes a tick's observations, so it sees the
states of the robots' steps on the tick before, which it has waited for: the task trace (the
search task's log, say) records a change one sensing tick later than bench mode does. Only
the mode and the mirrored variables follow the robots; a replica's other variables stay at
their initial values. The trace's initial modes are the replicas' modes from before any
report.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any

from agent.automaton.model import EdgeKind
from agent.engine import EngineEvent, RoleEngine, Transition
from agent.liveness import heartbeat_deadline_s, lease_s
from agent.process import HEARTBEAT_PERIOD_S
from agent.timeline import PHASES
from netem.faults import loss_kinds_text
from rolecast.sim.trace import LOST, Trace, exclusive_overlaps, fall_silent
from rolecast.tasks.base import Binding, RunOptions
from wire.guard import drops_from
from wire.latency import Histogram
from wire.messages import Event
from wire.team import (
    REPORT_EVENT,
    REPORT_FINAL,
    REPORT_LATENCY,
    REPORT_PEER_BACK,
    REPORT_PEER_LOST,
    REPORT_PHASE,
    REPORT_SENT_BY_NAME,
    REPORT_STATE,
    REPORT_TRANSITION,
    REPORT_TRANSITIONS,
    decode_state,
    transitions_rows,
)
from world.process import WorldConfig, WorldOutcome
from world.sim import WorldSim


class Collector:
    """Every robot's reports, deduplicated by report number; the mirror of their task state.

    With `replicas`, each robot's ``task_state`` reports are applied to its replica engine
    as they arrive, newest report number only (see the module docstring).
    """

    def __init__(self, replicas: Mapping[int, RoleEngine] | None = None) -> None:
        self.reports: dict[int, dict[int, Event]] = {}
        self.replicas: Mapping[int, RoleEngine] = replicas or {}
        self.initial: dict[int, str] = {r: e.mode for r, e in self.replicas.items()}
        self._fresh = {r: (e.mode, dict(e.vars)) for r, e in self.replicas.items()}
        self.state_seq: dict[int, int] = {}  # robot -> number of the state report applied
        self.state_applied: dict[int, int] = {}  # robot -> state reports applied
        self.state_rejected = 0
        self.malformed = 0  # reports dropped as unreadable

    def add(self, key: str, event: Event) -> None:
        """Keep one report (the world's ``on_report`` hook); mirror a newer task state.

        A report whose data the summary could not read (a transition of an unknown kind, a
        counter that is not a number) is counted in ``malformed`` and not kept: it was not a
        robot's, and building the summary must not fail on it."""
        if not well_formed(event):
            self.malformed += 1
            return
        # The first report of a number wins: a resent one is the same report, and a later
        # one under a number already taken is not the robot's.
        self.reports.setdefault(event.sender, {}).setdefault(event.seq, event)
        if event.name == REPORT_STATE:
            self._mirror(event)

    def _mirror(self, event: Event) -> None:
        replica = self.replicas.get(event.sender)
        if replica is None or event.seq <= self.state_seq.get(event.sender, 0):
            return
        try:
            mode, values = decode_state(event.data)
            replica.mirror(mode, values)
        except ValueError:  # a malformed report, or an unknown mode or variable
            self.state_rejected += 1
            return
        self.state_seq[event.sender] = event.seq
        self.state_applied[event.sender] = self.state_applied.get(event.sender, 0) + 1

    def gone(self, robot: int) -> None:
        """A robot's process has gone (the world's ``on_gone`` hook): its replica holds
        nothing from now on (its initial mode and variables, so the task's trace shows its
        commitments released at its death), and reports that still come from it are not
        applied."""
        replica = self.replicas.get(robot)
        if replica is None:
            return
        mode, values = self._fresh[robot]
        replica.mirror(mode, values)
        self.state_seq[robot] = sys.maxsize

    def mirror_summary(self) -> dict[str, Any]:
        """The mirror's figures: each replica's mode now, reports applied, reports rejected."""
        return {
            "modes": {str(r): e.mode for r, e in sorted(self.replicas.items())},
            "applied": {str(r): n for r, n in sorted(self.state_applied.items())},
            "rejected": self.state_rejected,
        }

    def _all(self, name: str) -> list[Event]:
        found = [e for by_seq in self.reports.values() for e in by_seq.values() if e.name == name]
        return sorted(found, key=lambda e: (e.t_s, e.sender, e.seq))

    def _last(self, robot: int, name: str) -> Event | None:
        found = [e for e in self.reports.get(robot, {}).values() if e.name == name]
        return max(found, key=lambda e: e.seq) if found else None

    def trace(self, initial: Mapping[int, str]) -> Trace:
        """The run's trace, in bench mode's order."""
        trace = Trace(initial=dict(initial))
        rows = [
            (e.t_s, e.sender, e.seq, i, _transition(e.t_s, e.sender, row))
            for e in self._all(REPORT_TRANSITION) + self._all(REPORT_TRANSITIONS)
            for i, row in enumerate(_rows(e))
        ]
        trace.transitions = [row[-1] for row in sorted(rows, key=lambda r: r[:4])]
        trace.events = [_engine_event(e) for e in self._all(REPORT_EVENT)]
        return trace

    def final(self, robot: int) -> Mapping[str, Any]:
        """A robot's final counters ({} if it sent none)."""
        event = self._last(robot, REPORT_FINAL)
        return dict(event.data) if event is not None else {}

    def sent_by_name(self, robot: int) -> dict[str, int]:
        """How many events of each name a robot sent."""
        event = self._last(robot, REPORT_SENT_BY_NAME)
        return {k: int(v) for k, v in event.data.items()} if event is not None else {}

    def missing(self, robot: int) -> int:
        """Reports a robot sent that did not arrive (-1 if its final report is missing)."""
        final = self.final(robot)
        if not final:
            return -1
        n = int(final["n_reports"])
        return n - sum(1 for seq in self.reports.get(robot, {}) if seq <= n)

    def gaps(self, robot: int) -> list[int]:
        """The numbers of a robot's reports that did not arrive (up to its final one)."""
        final = self.final(robot)
        n = int(final.get("n_reports", 0))
        return [seq for seq in range(1, n + 1) if seq not in self.reports.get(robot, {})]

    def peer_changes(self) -> list[list[object]]:
        """[t_s, robot, peer, what, wall_s] for every loss ("token"/"heartbeat") and return."""
        rows: list[list[object]] = []
        for e in self._all(REPORT_PEER_LOST) + self._all(REPORT_PEER_BACK):
            what = e.data.get("reason", "back")
            rows.append([round(e.t_s, 6), e.sender, e.data.get("peer"), what, e.data.get("wall_s")])
        return sorted(rows, key=lambda r: (float(str(r[0])), int(str(r[1]))))

    def latency(self, name: str = REPORT_LATENCY) -> Histogram:
        """Every robot's latency histogram (or the one of report `name`), merged."""
        hist = Histogram()
        for one in self.latencies(name).values():
            hist.merge(one)
        return hist

    def latencies(self, name: str) -> dict[int, Histogram]:
        """Each robot's histogram of report `name` (``REPORT_LATENCY``, a ``REPORT_PHASE``)."""
        hists = {}
        for robot in self.reports:
            event = self._last(robot, name)
            if event is not None:
                hists[robot] = Histogram.from_data(event.data)
        return hists


EDGE_KINDS = frozenset(k.value for k in EdgeKind)
_TEXT_FIELDS = {
    REPORT_TRANSITION: ("source", "target", "kind", "reason"),
    REPORT_EVENT: ("kind", "detail"),
}


def well_formed(e: Event) -> bool:
    """True if the summary can read the report's data (see ``Collector.add``)."""
    d = e.data
    if e.name in _TEXT_FIELDS:
        texts = all(type(d.get(k)) is str for k in _TEXT_FIELDS[e.name])
        return texts and (e.name != REPORT_TRANSITION or d["kind"] in EDGE_KINDS)
    if e.name == REPORT_TRANSITIONS:
        rows = transitions_rows(d)
        return rows is not None and len(rows) > 0 and all(r[2] in EDGE_KINDS for r in rows)
    if e.name == REPORT_FINAL:
        numbers = all(isinstance(v, int | float) for k, v in d.items() if k != "mode")
        return numbers and type(d.get("n_reports")) is int
    if e.name == REPORT_SENT_BY_NAME:
        return all(type(v) is int for v in d.values())
    return True


def _rows(e: Event) -> list[tuple[str, str, str, str]]:
    """The (source, target, kind, reason) of each transition a well-formed report carries."""
    if e.name == REPORT_TRANSITIONS:
        return transitions_rows(e.data) or []
    d = e.data
    return [(str(d["source"]), str(d["target"]), str(d["kind"]), str(d["reason"]))]


def _transition(t_s: float, robot: int, row: tuple[str, str, str, str]) -> Transition:
    source, target, kind, reason = row
    return Transition(t_s, robot, source, target, EdgeKind(kind), reason)


def _engine_event(e: Event) -> EngineEvent:
    return EngineEvent(e.t_s, e.sender, str(e.data["kind"]), str(e.data["detail"]))


def _counters(collector: Collector, robots: list[int]) -> dict[str, int]:
    def total(name: str) -> int:
        return sum(int(collector.final(r).get(name, 0)) for r in robots)

    return {
        "messages_sent": total("sent"),
        "messages_lost": total("net_dropped"),
        "messages_duplicated": total("net_duplicated"),
        "retransmissions": total("retransmissions"),
        "unhandled": total("unhandled"),
    }


def _replicas(replicas: Mapping[int, RoleEngine], collector: Collector) -> None:
    """Give each replica engine the counters its robot reported."""
    for robot, engine in replicas.items():
        final = collector.final(robot)
        engine.sent_by_name = collector.sent_by_name(robot)
        for name in ("sent", "unhandled", "self_transitions"):
            engine.counters[name] = int(final.get(name, 0))


USAGE = ("cpu_s", "wall_s", "rss_kb", "rss_peak_kb", "pss_kb")


def _processes(
    out: WorldOutcome, collector: Collector, robots: list[int]
) -> dict[str, dict[str, Any]]:
    """CPU seconds, wall seconds and memory of each process, over the run."""
    rows = {"world": {k: out.usage.get(k) for k in USAGE}}
    for r in robots:
        final = collector.final(r)
        rows[str(r)] = {k: final.get(k) for k in USAGE}
    return rows


def _drops(out: WorldOutcome, collector: Collector, robots: list[int]) -> dict[str, Any]:
    """Frames each process dropped on receive, by kind (``wire.guard``), with the frames its
    bus could not decode and those Zenoh's access control dropped (``wire.acl_count``; a
    secured team's router has a row of its own); a robot's also count the results it took
    back and the observations no newer than its last step (``obs_stale``: after a stall, or
    copies of old ones)."""
    rows: dict[str, dict[str, int]] = {
        "world": {
            **out.receive_drops,
            **{name: int(out.bus.get(name, 0)) for name in ("decode_errors", "acl_denied")},
        }
    }
    for r in robots:
        final = collector.final(r)
        row = drops_from(final.items())
        for name in ("decode_errors", "acl_denied", "results_revoked", "obs_stale"):
            row[name] = int(final.get(name, 0))
        rows[str(r)] = row
    rows["world"]["malformed"] = collector.malformed
    if out.router_acl_denied is not None:  # a secured team's router said what it dropped
        rows["router"] = {"acl_denied": out.router_acl_denied}
    total = sum(n for row in rows.values() for n in row.values())
    return {"total": total, **rows}


def _team(cfg: WorldConfig, out: WorldOutcome, collector: Collector) -> dict[str, Any]:
    robots = list(cfg.robots)
    net = {
        k: sum(int(collector.final(r).get(f"net_{k}", 0)) for r in robots)
        for k in ("sent", "delivered", "dropped", "duplicated")
    }
    hist = collector.latency()
    return {
        "rtf": cfg.rtf,
        "robots": robots,
        "wall_s": round(out.wall_s, 3),
        "ticks": out.ticks,
        "late_ticks": out.late_ticks,
        "overrun_rate": round(out.late_ticks / out.ticks, 6) if out.ticks else 0.0,
        "steps": out.pace.steps,
        "late_steps": out.pace.late,
        "lag_max_s": round(out.pace.lag_max_s, 6),
        "commands_late": {str(r): n for r, n in sorted(out.commands_late.items())},
        "robots_lost": {str(r): why for r, why in sorted(out.robots_lost.items())},
        "peer_changes": collector.peer_changes(),
        "mirror": collector.mirror_summary(),
        "reports_missing": {str(r): collector.missing(r) for r in robots if collector.missing(r)},
        "report_gaps": {str(r): collector.gaps(r)[:10] for r in robots if collector.gaps(r)},
        "world_bus": out.bus,
        "receive_drops": _drops(out, collector, robots),
        "processes": _processes(out, collector, robots),
        "net": net,
        "step_ms_max": {str(r): collector.final(r).get("step_ms_max") for r in robots},
        "step_ms_mean": {str(r): collector.final(r).get("step_ms_mean") for r in robots},
        "latency": percentiles(hist),
        "phases": _phases(out, collector),
    }


def percentiles(hist: Histogram) -> dict[str, Any]:
    """A histogram's sample count, p50 and p99 (ms; None when it is empty)."""
    p50, p99 = hist.percentile_s(0.5), hist.percentile_s(0.99)
    return {
        "samples": hist.total,
        "p50_ms": None if p50 is None else round(p50 * 1e3, 4),
        "p99_ms": None if p99 is None else round(p99 * 1e3, 4),
    }


def _phases(out: WorldOutcome, collector: Collector) -> dict[str, Any]:
    """Where a tick's time went (``agent.timeline``): the world's wait from a tick's
    publication to each command and to the last one, and the robots' phases, merged, with the
    highest of the robots' own p99 for each."""
    rows: dict[str, Any] = {
        "tick_to_cmd": percentiles(out.tick_to_cmd),
        "tick_to_all": percentiles(out.tick_to_all),
    }
    for name in PHASES:
        hists = collector.latencies(REPORT_PHASE + name)
        merged = Histogram()
        for one in hists.values():
            merged.merge(one)
        p99s = [p for one in hists.values() if (p := one.percentile_s(0.99)) is not None]
        worst = round(max(p99s) * 1e3, 4) if p99s else None
        rows[name] = {**percentiles(merged), "robot_p99_ms_max": worst}
    finals = [collector.final(r) for r in collector.reports]
    rows["peer_traffic"] = {  # peer messages taken in, and how many in a tick's critical path
        name: sum(int(f.get(name, 0)) for f in finals)
        for name in ("peer_in", "peer_ahead_of_obs", "peer_in_step")
    }
    return rows


def _end_the_gone(trace: Trace, gone_at_s: Mapping[int, float]) -> None:
    """A robot whose process died holds no role after it died: it moves to "Lost" then.

    Without this its last role (Lead, say) would last to the end of the trace and overlap its
    successor's, though nothing acts in it any more.
    """
    for robot, t_s in sorted(gone_at_s.items()):
        mode = trace.initial.get(robot, LOST)
        for t in trace.transitions:
            if t.robot == robot and t.t_s <= t_s:
                mode = t.target
        lost = Transition(t_s, robot, mode, LOST, EdgeKind.REALLOCATION, "process lost")
        trace.transitions.append(lost)
    trace.transitions.sort(key=lambda t: (t.t_s, t.robot))  # stable: keeps each robot's order


def _end_the_silent(
    trace: Trace, answered_at_s: Mapping[int, float], lease_s: float, end_s: float
) -> None:
    """A robot that stopped stepping holds no exclusive role beyond its lease.

    Its lease (`agent.engine`) runs from confirmations of States it sent, so it ends at most
    ``lease_s`` after its latest step; a robot that wakes again records the lapse itself, but
    one still stopped when the run ends (SIGSTOP) reports nothing more, and its last role
    would last to the end of the trace. It moves to "Silent" when its lease must have ended.
    """
    for robot, answered_s in sorted(answered_at_s.items()):
        until_s = answered_s + lease_s
        later = [t for t in trace.transitions if t.robot == robot and t.t_s > answered_s]
        if until_s < end_s and not later:
            fall_silent(trace, robot, until_s)


def _lease_of(replicas: Mapping[int, RoleEngine], opts: RunOptions) -> float:
    """The lease the robots hold exclusive roles on (`agent.process` sets it so)."""
    period_s = next(iter(replicas.values())).state_period_s or HEARTBEAT_PERIOD_S
    return lease_s(heartbeat_deadline_s(period_s, opts.state_loss_p), period_s)


def summarize(
    binding: Binding,
    world: WorldSim,
    replicas: Mapping[int, RoleEngine],
    opts: RunOptions,
    cfg: WorldConfig,
    outcome: WorldOutcome,
    collector: Collector,
) -> dict[str, Any]:
    """The JSON summary of a team-mode run: bench mode's fields, then a "team" section."""
    trace = collector.trace({r: collector.initial.get(r, e.mode) for r, e in replicas.items()})
    end_s = outcome.t_s
    _end_the_gone(trace, outcome.gone_at_s)
    _end_the_silent(trace, outcome.answered_at_s, _lease_of(replicas, opts), end_s)
    overlaps = exclusive_overlaps(trace.initial, trace.transitions, binding.exclusive, end_s)
    changes = trace.role_changes()
    _replicas(replicas, collector)
    return {
        "task": binding.name,
        "completed": outcome.end_reason == "completed",
        "end_reason": outcome.end_reason,
        "sim_time_s": round(end_s, 6),
        "seed": opts.seed,
        "loss": opts.loss_p,
        "loss_kinds": loss_kinds_text(opts.loss_kinds),
        "leader_changes": max(0, sum(1 for c in changes if c[3] == "Lead") - 1),
        "two_leaders": len(overlaps),
        "dropped": outcome.drops,
        "role_changes": changes,
        **_counters(collector, sorted(replicas)),
        **binding.summary(world, replicas),
        "trace_hash": trace.digest(),
        "team": _team(cfg, outcome, collector),
    }
