"""Recordings of runs for the rerun viewer: the only module that imports rerun.

Theory of operation
-------------------
A `Recorder` owns one rerun recording stream: application id ``rolecast`` and a recording id
chosen by the caller, so that every process of a team run writes into the same recording and
the per-process files `merge` into one run. rerun is imported when a recorder is made, never
when this module is imported, so a robot process pays for it only when recording is asked.

Sinks (`Sinks`): a file (headless, CI-safe), a spawned local viewer, a running viewer at a URL.
A viewer is probed with one short TCP connect before anything is sent to it; one that cannot
be reached (no display, no viewer binary, nothing listening) is reported in one warning line
and dropped, so a run never crashes or waits on it (rerun's own gRPC client would retry for
seconds on every flush).

Entities, on the ``sim_time`` timeline (seconds), in world coordinates (metres):

* ``world/arena``, ``world/walls``, ``world/obstacles/...``, ``world/goal`` — static, once;
* ``world/objects/<id>`` — the object's outline labelled with its {k, v}, green in the goal;
* ``robots/<id>/body`` — a disc coloured by role, labelled "<id> <role>"; ``heading``;
  ``sensing`` (its sensing circle); ``arm`` (latch to anchor, green to red as it deflects);
* ``robots/<id>/velocity`` and ``utility`` — scalar series; ``role`` — a state timeline;
* ``robots/<id>/messages`` — arrows to the receivers of the events and acks it sent this tick
  (offer, offer:resign, request, accept, confirm, pass, decline, docked, ack); ``lost`` —
  arrows from the senders of what its links lost; ``log`` — both as text; ``path`` — its plan
  while it leads.

The work is split as a team's processes are: `world_frame` logs what the world knows (bodies,
arms, objects, speeds), `robot_frame` what one robot knows (role, messages, utility, plan).
rerun joins the two halves of ``robots/<id>/body`` (positions from the world, colour and label
from the robot). A bench run does both through `on_tick`, the hook of `world_run.run`.
"""

from __future__ import annotations

import contextlib
import math
import subprocess
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rolecast.recording.scene import (
    DEFLECTION_M_MAX,
    ROLE_COLORS,
    LossWatch,
    Mark,
    Point,
    Scene,
    deflection_color,
    label_positions,
    label_text,
    lost_marks,
    object_label_at,
    robot_color,
    role_color,
    scene_of,
    sent_marks,
)
from rolecast.recording.tools import (
    INSTALL_HINT,
    VIEWER_PORT,
    RecordingError,
    address_of,
    compact,
    flush_on_signals,
    merge,
    reachable,
    rerun_binary,
    viewer_problem,
)
from wire.body import forward_speed

if TYPE_CHECKING:
    from agent.engine import StepResult
    from rolecast.sim.lockstep import Bench
    from scenarios.schema import Scenario
    from wire.body import Observation
    from wire.messages import PeerMessage
    from world.snapshot import ArmState, ObjectState, Snapshot

__all__ = [
    "APPLICATION_ID",
    "TIMELINE",
    "Recorder",
    "RecordingError",
    "Scene",
    "Sinks",
    "blueprint",
    "flush_on_signals",
    "merge",
    "recording",
    "rerun_binary",
    "scene_of",
    "send_file",
    "viewer_problem",
]

APPLICATION_ID = "rolecast"
TIMELINE = "sim_time"
FLUSH_TIMEOUT_S = 2.0
PER_ROBOT_PLOTS_MAX = 4  # more robots share one plot with a legend
MIN_ROLE_SHOWN_S = 1.0  # the role lanes show a role this long at least, so Wait is visible
ARENA_MARGIN_M = 0.5
SENSING_ALPHA = 0x40
SEND_TIMEOUT_S = 30.0
Warn = Callable[[str], None]


@dataclass(frozen=True)
class Sinks:
    """Where a recording goes: a file, a spawned viewer, a running viewer at a URL."""

    path: Path | None = None
    view: bool = False
    url: str | None = None

    def any(self) -> bool:
        """True if at least one sink is asked for."""
        return self.path is not None or self.view or self.url is not None


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def blueprint(
    robots: Sequence[int],
    *,
    arena_m: tuple[float, float] | None = None,
    utility: bool = False,
) -> Any:
    """The default layout: the arena beside the robots' speeds, the role timelines and the
    message log; side panels collapsed, the time cursor paused at the start."""
    import rerun.blueprint as rrb

    plots = _plots(robots, utility)
    roles = rrb.StateTimelineView(
        contents=_each(robots, "role"), name=f"roles (each shown ≥ {MIN_ROLE_SHOWN_S:g} s)"
    )
    log = rrb.TextLogView(contents=_each(robots, "log"), name="messages")
    if len(robots) > PER_ROBOT_PLOTS_MAX:  # room for the legend and a lane per robot
        right = rrb.Vertical(rrb.Tabs(*plots), roles, log, row_shares=[4, 4, 2])
    else:  # the plots tall enough for labelled ticks
        right = rrb.Vertical(*plots, roles, log, row_shares=[3] * len(plots) + [3, 2])
    bounds = None
    if arena_m is not None:  # 2D views draw +y down; the arena is flipped into y <= 0
        (w, h), m = arena_m, ARENA_MARGIN_M
        bounds = rrb.VisualBounds2D(x_range=(-m, w + m), y_range=(-(h + m), m))
    arena = rrb.Spatial2DView(
        origin="/", contents=["/world/**", "/robots/**"], name="arena [m]", visual_bounds=bounds
    )
    return rrb.Blueprint(
        rrb.Horizontal(arena, right, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="paused"),
    )


def _each(robots: Sequence[int], part: str) -> list[str]:
    return [f"/robots/{r}/{part}" for r in robots]  # no "*" in query expressions


def _plots(robots: Sequence[int], utility: bool) -> list[Any]:
    """Velocity plots, one a robot for small teams (the title names it; no legend over the
    line), else one with a legend naming each robot in its colour; utility likewise."""
    import rerun.blueprint as rrb

    # No fixed ranges: one wide enough for every speed leaves a short plot a single labelled
    # tick ("0"); rerun's own fit to the data labels several.
    legend = rrb.PlotLegend(corner="RightBottom")
    if len(robots) <= PER_ROBOT_PLOTS_MAX:
        hidden = rrb.PlotLegend(visible=False)
        plots = [
            rrb.TimeSeriesView(
                origin=f"/robots/{r}/velocity",
                name=f"robot {r}: v [m/s]",
                plot_legend=hidden,
            )
            for r in robots
        ]
    else:
        velocity = _each(robots, "velocity")
        plots = [rrb.TimeSeriesView(contents=velocity, name="v [m/s]", plot_legend=legend)]
    if utility:
        mu = rrb.TimeSeriesView(
            contents=_each(robots, "utility"), name="utility μ", plot_legend=legend
        )
        plots.append(mu)
    return plots


CLEARED, RETIRED = "cleared", "retired"  # what an entity shows that is not drawn


@dataclass
class _Shown:
    """What is on screen for one robot, so only changes are logged."""

    role: str | None = None
    role_shown_s: float = -math.inf  # when the role lane last changed
    label: str | None = None
    sent: bool = False
    lost: bool = False
    path: bool = False


class Recorder:
    """One run's rerun recording; see the module docstring."""

    def __init__(
        self,
        sinks: Sinks,
        *,
        recording_id: str | None = None,
        scene: Scene | None = None,
        warn: Warn = _stderr,
    ) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise RecordingError(f"recording needs rerun-sdk ({INSTALL_HINT})") from None
        self._rr: Any = rr
        self._warn = warn
        self.scene = scene or Scene()
        self._rec: Any = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        targets = self._targets(sinks)
        self.enabled = bool(targets)
        if targets:
            self._rec.set_sinks(*targets)
        self._static_done = False
        self._closed = False
        self._shown: dict[int, _Shown] = {}
        self._drawn: dict[str, object] = {}  # what each world entity shows (`_changed`)
        self._losses = LossWatch()

    @property
    def recording_id(self) -> str:
        """The recording id (the same in every process of one run)."""
        return str(self._rec.get_recording_id())

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Flush everything to the sinks and close them; later calls do nothing."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            self._warn(f"warning: recording not fully flushed: {exc}")
        self._rec.disconnect()
        if self._file is not None and self._file.is_file():
            try:
                compact(self._file)
            except (RecordingError, OSError, subprocess.SubprocessError) as exc:
                self._warn(f"warning: recording not compacted ({exc}); it opens slower")

    # -- sinks ------------------------------------------------------------------------------

    def _targets(self, sinks: Sinks) -> list[Any]:
        targets: list[Any] = []
        self._file = sinks.path
        if sinks.path is not None:
            sinks.path.parent.mkdir(parents=True, exist_ok=True)
            targets.append(self._rr.FileSink(str(sinks.path)))
        urls = self._spawn() if sinks.view else []
        urls += [] if sinks.url is None else [sinks.url]
        for url in dict.fromkeys(urls):
            address = address_of(url)
            if address is None:
                self._warn(f"warning: --rerun-url: cannot read {url!r}; not streaming to it")
            elif not reachable(address):
                self._warn(f"warning: no rerun viewer at {url}; the run goes on without it")
            else:
                targets.append(self._rr.GrpcSink(url))
        return targets

    def _spawn(self) -> list[str]:
        problem = viewer_problem()
        if problem is not None:
            self._warn(f"warning: {problem}; the run goes on without a viewer")
            return []
        if not reachable(("127.0.0.1", VIEWER_PORT)):  # else reuse the viewer running there
            try:
                self._rr.spawn(
                    port=VIEWER_PORT,
                    connect=False,
                    executable_path=str(rerun_binary()),
                    recording=self._rec,
                )
            except (RuntimeError, OSError) as exc:
                self._warn(f"warning: cannot start the rerun viewer ({exc}); going on without it")
                return []
        return [f"rerun+http://127.0.0.1:{VIEWER_PORT}/proxy"]

    # -- the world's half -------------------------------------------------------------------

    def _log(self, entity: str, archetype: Any, *, static: bool = False) -> None:
        self._rec.log(entity, archetype, static=static)

    def _clear(self, entity: str) -> None:
        self._rec.log(entity, self._rr.Clear(recursive=False))

    def log_static(self, snap: Snapshot) -> None:
        """Arena, walls, obstacles, goal, role colours and the layout (once per recording)."""
        if self._static_done or not self.enabled:
            return
        self._static_done = True
        rr = self._rr
        for root in ("world", "robots"):  # 2D views draw +y down; flip so that +y is up
            self._log(root, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        w, h = snap.arena_m
        arena = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (0.0, 0.0)]
        self._log("world/arena", rr.LineStrips2D([arena], colors=[0x808080FF]), static=True)
        walls = [list(o.vertices_m) for o in snap.obstacles if o.kind == "wall"]
        if walls:
            strips = rr.LineStrips2D(walls, radii=0.03, colors=[0x555555FF])
            self._log("world/walls", strips, static=True)
        self._log_obstacles(snap)
        if snap.goal is not None:
            x0, y0, x1, y1 = snap.goal
            goal = rr.Boxes2D(
                mins=[(x0, y0)], sizes=[(x1 - x0, y1 - y0)], labels=["goal"], colors=[0x2ECC71FF]
            )
            self._log("world/goal", goal, static=True)
        roles = sorted({*ROLE_COLORS, *self.scene.roles()})
        colors = np.array([role_color(r) for r in roles], dtype=np.uint32)
        config = rr.StateConfiguration(values=roles, colors=colors)
        robots = sorted(r.id for r in snap.robots)
        for robot in robots:
            self._log(f"robots/{robot}/role", config, static=True)
            series = rr.SeriesLines(names=[f"robot {robot}"], colors=[robot_color(robot)])
            self._log(f"robots/{robot}/velocity", series, static=True)
            self._log(f"robots/{robot}/utility", series, static=True)
        scene = self.scene
        layout = blueprint(
            robots,
            arena_m=snap.arena_m,
            utility=scene.has_utility,
        )
        self._rec.send_blueprint(layout)

    def _log_obstacles(self, snap: Snapshot) -> None:
        rr, color = self._rr, [0x7F8C8DFF]
        polygons = [[*o.vertices_m, o.vertices_m[0]] for o in snap.obstacles if o.kind == "polygon"]
        discs = [o for o in snap.obstacles if o.kind == "disc"]
        if polygons:
            strips = rr.LineStrips2D(polygons, colors=color)
            self._log("world/obstacles/polygons", strips, static=True)
        if discs:
            centers = [o.center_m for o in discs]
            half = [(o.radius_m, o.radius_m) for o in discs]
            shape = rr.Ellipses2D(centers=centers, half_sizes=half, colors=color)
            self._log("world/obstacles/discs", shape, static=True)

    def world_frame(self, snap: Snapshot) -> None:
        """What the world knows at snap.t_s: bodies, headings, sensing, arms, objects, speeds."""
        if not self.enabled:
            return
        self.log_static(snap)
        self._rec.set_time(TIMELINE, duration=snap.t_s)
        rr, sensing = self._rr, self.scene.sensing_m
        arms = {a.robot: a for a in snap.arms}
        shown = [o for o in snap.objects if not o.retired]
        objects = [(o.pose[0], o.pose[1]) for o in shown] + [object_label_at(o) for o in shown]
        places = [(r.pose[0], r.pose[1], r.radius_m) for r in snap.robots]
        labels = label_positions(places, objects)
        for r, label in zip(snap.robots, labels, strict=True):
            base = f"robots/{r.id}"
            if self._changed(f"{base}/body", r.pose):
                self._log_body(r.id, r.pose, r.radius_m, sensing.get(r.id))
            if self._changed(f"{base}/label", label):  # (it makes way for what comes near)
                self._log(f"{base}/label", rr.Points2D.from_fields(positions=[label], radii=[0.0]))
            self._log(f"{base}/velocity", rr.Scalars([forward_speed(r.pose, r.vel)]))
            self._log_arm(r.id, r.arm, arms.get(r.id))
        for o in snap.objects:
            self._log_object(o)

    def _changed(self, entity: str, drawn: object) -> bool:
        """True (and noted) if `drawn`, what `entity` is to show, is not what it shows: the
        viewer shows an entity's latest value, so an unchanged one is not logged again (a
        recording of robots and objects at rest stays small and opens fast)."""
        if self._drawn.get(entity, CLEARED) == drawn:
            return False
        self._drawn[entity] = drawn
        return True

    def _log_body(
        self,
        robot: int,
        pose: tuple[float, float, float],
        radius_m: float,
        sensing_m: float | None,
    ) -> None:
        """A robot's disc, its heading and its sensing circle."""
        rr, base, (x, y, th) = self._rr, f"robots/{robot}", pose
        self._log(f"{base}/body", rr.Points2D.from_fields(positions=[(x, y)], radii=[radius_m]))
        tip = (x + radius_m * math.cos(th), y + radius_m * math.sin(th))
        heading = rr.LineStrips2D([[(x, y), tip]], radii=0.03, colors=[robot_color(robot)])
        self._log(f"{base}/heading", heading)
        if sensing_m is not None:  # faint: what a robot can sense, not what to look at
            circle = rr.Ellipses2D(
                centers=[(x, y)],
                half_sizes=[(sensing_m, sensing_m)],
                line_radii=0.01,
                colors=[robot_color(robot, SENSING_ALPHA)],
            )
            self._log(f"{base}/sensing", circle)

    def _log_arm(self, robot: int, arm: tuple[float, ...], state: ArmState | None) -> None:
        entity = f"robots/{robot}/arm"
        if state is None:
            if self._changed(entity, CLEARED):
                self._clear(entity)
            return
        limit = self.scene.deflection_m_max.get(robot, DEFLECTION_M_MAX)
        color = deflection_color(math.hypot(arm[0], arm[1]) / limit)
        line = [[state.latch_m, state.anchor_m]]
        if self._changed(entity, (state.latch_m, state.anchor_m, color)):
            self._log(entity, self._rr.LineStrips2D(line, radii=0.02, colors=[color]))

    def _log_object(self, o: ObjectState) -> None:
        entity = f"world/objects/{o.id}"
        if not self._changed(entity, RETIRED if o.retired else (o.pose, o.in_goal)):
            return
        if o.retired:
            self._rec.log(entity, self._rr.Clear(recursive=True))
            return
        x, y, th = o.pose
        color = 0x2E9E5BFF if o.in_goal else 0xA0522DFF
        style: dict[str, Any] = {"colors": [color]}
        tag = self._rr.Points2D.from_fields(  # robots' labels keep away from it
            positions=[object_label_at(o)],
            radii=[0.0],
            labels=[f"k={o.k} v={o.v:g}"],
            colors=[color],
        )
        self._log(f"{entity}/label", tag)
        if o.shape == "disc":
            half = [(o.size_m[0] / 2, o.size_m[0] / 2)]
            self._log(entity, self._rr.Ellipses2D(centers=[(x, y)], half_sizes=half, **style))
            return
        hl, hw = o.size_m[0] / 2, o.size_m[1] / 2
        c, s = math.cos(th), math.sin(th)
        corners = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)]
        outline = [(x + c * a - s * b, y + s * a + c * b) for a, b in corners]
        self._log(entity, self._rr.LineStrips2D([outline], radii=0.02, **style))

    # -- a robot's half ---------------------------------------------------------------------

    def robot_frame(
        self,
        t_s: float,
        robot: int,
        role: str,
        outbox: Sequence[PeerMessage],
        poses: Mapping[int, Point],
        *,
        utility: float | None = None,
        path: Sequence[Point] | None = None,
        lost_from: Sequence[tuple[int, str]] = (),
    ) -> None:
        """What robot `robot` knows at t_s: role, what it sent and lost, utility, plan.

        `poses` places the arrows: every robot's (x, y) that is known (the team's, in bench
        mode; its own and its peers' broadcast estimates, in a robot process).
        """
        if not self.enabled:
            return
        self._rec.set_time(TIMELINE, duration=t_s)
        rr, shown, base = self._rr, self._shown.setdefault(robot, _Shown()), f"robots/{robot}"
        if role != shown.role:
            first, shown.role = shown.role is None, role
            self._role_lane(base, role, t_s, shown)
            if first:  # the initial role is no change: the first change is shown when it is
                shown.role_shown_s = -math.inf
            self._log(f"{base}/body", rr.Points2D.from_fields(colors=[role_color(role)]))
        text = label_text(robot, role, poses)
        if text != shown.label:
            shown.label = text
            label = rr.Points2D.from_fields(colors=[role_color(role)], labels=[text])
            self._log(f"{base}/label", label)
        if utility is not None:
            self._log(f"{base}/utility", rr.Scalars([utility]))
        sent = sent_marks(robot, outbox, sorted(poses))
        lost = lost_marks(robot, lost_from)
        shown.sent = self._arrows(f"{base}/messages", sent, poses, shown.sent)
        shown.lost = self._arrows(f"{base}/lost", lost, poses, shown.lost)
        for mark in [*sent, *lost]:
            if mark.label != "ack":
                self._log(f"{base}/log", rr.TextLog(mark.text()))
        shown.path = self._path(f"{base}/path", path, shown.path)

    def _role_lane(self, base: str, role: str, t_s: float, shown: _Shown) -> None:
        """The role timeline's change, MIN_ROLE_SHOWN_S after the previous one at the earliest:
        a 0.1 s Wait would be a sliver no one sees (the arena's label has the exact time)."""
        shown.role_shown_s = max(t_s, shown.role_shown_s + MIN_ROLE_SHOWN_S)
        self._rec.set_time(TIMELINE, duration=shown.role_shown_s)
        self._log(f"{base}/role", self._rr.StateChange(state=[role]))
        self._rec.set_time(TIMELINE, duration=t_s)

    def _arrows(
        self, entity: str, marks: Sequence[Mark], poses: Mapping[int, Point], shown: bool
    ) -> bool:
        """Arrows from senders to receivers, or a clear once there are none; True if shown."""
        if not marks:
            if shown:
                self._clear(entity)
            return False
        origins = [poses.get(m.src, (0.0, 0.0)) for m in marks]
        ends = [poses.get(m.dst, o) for m, o in zip(marks, origins, strict=True)]
        arrows = self._rr.Arrows2D(
            origins=origins,
            vectors=[(b[0] - a[0], b[1] - a[1]) for a, b in zip(origins, ends, strict=True)],
            labels=[m.label for m in marks],
            colors=np.array([m.color for m in marks], dtype=np.uint32),  # 3 ints: not RGB
            radii=0.02,
        )
        self._log(entity, arrows)
        return True

    def _path(self, entity: str, path: Sequence[Point] | None, shown: bool) -> bool:
        if not path:
            if shown:
                self._clear(entity)
            return False
        self._log(entity, self._rr.LineStrips2D([list(path)], colors=[0x1F3A93FF]))
        return True

    # -- bench mode -------------------------------------------------------------------------

    def on_tick(
        self,
        snapshot: Snapshot,
        results: Sequence[StepResult],
        bench: Bench,
        obs: Mapping[int, Observation],
    ) -> None:
        """One bench tick: the world's frame, then every robot's (the hook of world_run.run)."""
        if not self.enabled:
            return
        self.world_frame(snapshot)
        poses = {r.id: (r.pose[0], r.pose[1]) for r in snapshot.robots}
        lost = self._losses.new_losses(bench.netem)
        for (robot, engine), result in zip(bench.engines.items(), results, strict=True):
            self.robot_frame(
                snapshot.t_s,
                robot,
                engine.mode,
                result.outbox,
                poses,
                utility=self.scene.utility(engine, obs.get(robot)),
                path=self.scene.planned_path(engine, obs.get(robot)),
                lost_from=lost.get(robot, ()),
            )


@contextlib.contextmanager
def recording(
    sinks: Sinks, scenario: Scenario | None = None, *, recording_id: str | None = None
) -> Iterator[Recorder | None]:
    """A recorder for these sinks (None when none is asked), closed on exit, SIGTERM and SIGINT."""
    if not sinks.any():
        yield None
        return
    scene = None if scenario is None else scene_of(scenario)
    recorder = Recorder(sinks, recording_id=recording_id, scene=scene)
    restore = flush_on_signals(recorder)
    try:
        yield recorder
    finally:
        recorder.close()
        restore()


def send_file(path: Path, url: str) -> None:
    """Send a recording file to a rerun server at `url` (its gRPC proxy), as one recording."""
    import rerun as rr

    stores = rr.chunk.RrdReader(path).recordings()
    if not stores:
        raise RecordingError(f"{path}: no recording in the file")
    store = stores[0]
    stream = rr.RecordingStream(store.application_id, recording_id=store.recording_id)
    stream.connect_grpc(url)
    try:
        stream.log_file_from_path(path)
        stream.flush(timeout_sec=SEND_TIMEOUT_S)
    finally:
        stream.disconnect()


def write_floor(path: Path) -> Path:
    """A recording of one point at two sim times: what opening any recording costs (the
    floor of `rolecast bench view`)."""
    import rerun as rr

    stream = rr.RecordingStream(APPLICATION_ID, recording_id="rolecast-floor")
    stream.save(str(path))
    for t_s in (0.0, 1.0):
        stream.set_time(TIMELINE, duration=t_s)
        stream.log("world/point", rr.Points2D([[t_s, t_s]]))
    stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
    stream.disconnect()
    return path
