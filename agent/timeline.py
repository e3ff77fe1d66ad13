"""The world's tick schedule as one robot sees it, and where a tick's time goes in the robot.

*The tick clock* (``TickClock``). The world publishes tick ``t_s`` (sim time) at a fixed wall
time, ``start + t_s / rtf`` (``world.pacing``: absolute deadlines), and every robot's
observation of it arrives some time later: a little on a quiet machine, tens of milliseconds
while twenty robots and their Zenoh threads wake on two cores at once. The robot estimates the
publication time of each tick as the earliest arrival it has seen, projected along the
schedule (``offset = min(arrival - t_s / rtf)``, allowed to move later by ``CREEP_WALL_S`` an
observation, should the world fall behind for good), so that what it times from a tick does
not move with its own lateness. Without a known rtf the ratio is estimated from the wall time
the run has taken so far per second of sim time.

*Phases* (``TickPhases``, kept only when probing, for ``rolecast bench team``): histograms of
the wall time from an observation's arrival in this process (stamped by the bus's receiving
thread) to the start of its step and to the publication of its command, and of peer latency
(``wire.latency``) split by when in the tick the message was sent: in the tick's *burst* (the
first ``BURST_SHARE`` of the tick, when the team steps) or in the quiet rest of it.
"""

from __future__ import annotations

from wire.latency import Histogram

CREEP_WALL_S = 0.002  # per observation: how fast the estimate follows a world that slipped
BURST_SHARE = 0.3  # the first 30 % of a tick: every robot steps then
PHASES = ("obs_to_step", "obs_to_cmd", "peer_burst", "peer_quiet")  # TickPhases.histograms()


class TickClock:
    """Wall times of the world's ticks, from the arrival times of this robot's observations."""

    def __init__(self, rtf: float | None) -> None:
        self._wall_per_sim = 1.0 / rtf if rtf else None
        self._offset_s: float | None = None  # wall time of sim time 0
        self._rtf_known = bool(rtf)
        self._first: tuple[float, float] | None = None  # (t_s, arrived_wall_s)
        self._last: tuple[float, float] | None = None
        self.tick_sim_s: float | None = None  # sim time between two observations

    @property
    def ready(self) -> bool:
        """True once the schedule is known (two observations at least)."""
        return self._offset_s is not None and self.tick_sim_s is not None

    def observed(self, t_s: float, arrived_wall_s: float) -> None:
        """Take in one observation's sim time and its arrival (wall clock)."""
        last, self._last = self._last, (t_s, arrived_wall_s)
        if self._first is None:
            self._first = (t_s, arrived_wall_s)
        if last is not None and t_s > last[0]:
            gap_s = t_s - last[0]
            self.tick_sim_s = gap_s if self.tick_sim_s is None else min(self.tick_sim_s, gap_s)
        if not self._rtf_known and t_s > self._first[0]:  # over all the run so far
            span_s = (arrived_wall_s - self._first[1]) / (t_s - self._first[0])
            self._wall_per_sim = max(1e-6, span_s)
        if self._wall_per_sim is None:
            return
        offset_s = arrived_wall_s - t_s * self._wall_per_sim
        if self._offset_s is None or offset_s < self._offset_s + CREEP_WALL_S:
            self._offset_s = offset_s
        else:
            self._offset_s += CREEP_WALL_S

    def tick_wall_s(self) -> float:
        """Wall time between two ticks (0 until known)."""
        if self.tick_sim_s is None or self._wall_per_sim is None:
            return 0.0
        return self.tick_sim_s * self._wall_per_sim

    def published_s(self, t_s: float) -> float:
        """The wall time at which tick `t_s` was (or will be) published."""
        if self._offset_s is None or self._wall_per_sim is None:
            raise RuntimeError("the tick clock has seen no observation yet")
        return self._offset_s + t_s * self._wall_per_sim

    def phase(self, wall_s: float) -> float:
        """Where in its tick wall time `wall_s` falls, from 0 (the tick's publication) to 1."""
        tick_s = self.tick_wall_s()
        if not self.ready or tick_s <= 0.0:
            return 0.0
        return ((wall_s - self.published_s(0.0)) / tick_s) % 1.0


class TickPhases:
    """Where a tick's time went in this robot (see the module docstring)."""

    def __init__(self, clock: TickClock) -> None:
        self.clock = clock
        self.obs_to_step = Histogram()
        self.obs_to_cmd = Histogram()
        self.peer_burst = Histogram()
        self.peer_quiet = Histogram()

    def stepped(self, arrived_wall_s: float, began_wall_s: float, published_wall_s: float) -> None:
        """One observation's arrival, the start of its step and its command's publication."""
        self.obs_to_step.add(began_wall_s - arrived_wall_s)
        self.obs_to_cmd.add(published_wall_s - arrived_wall_s)

    def peer(self, sent_wall_s: float, latency_s: float) -> None:
        """One peer message's latency, by the phase of the tick it was sent in."""
        burst = self.clock.phase(sent_wall_s) < BURST_SHARE
        (self.peer_burst if burst else self.peer_quiet).add(latency_s)

    def histograms(self) -> dict[str, Histogram]:
        """The phases by report name (``wire.team.REPORT_PHASES``)."""
        hists = (self.obs_to_step, self.obs_to_cmd, self.peer_burst, self.peer_quiet)
        return dict(zip(PHASES, hists, strict=True))
