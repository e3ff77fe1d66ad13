"""Team mode's recording: one rerun recording per run, written in parts by every process.

Theory of operation
-------------------
The launcher (`rolecast team up --record PATH.rrd`) chooses one recording id and gives every
child ``--record PART --recording-id ID``, its part being ``PATH.rrd.parts/world.rrd`` or
``robot-<id>.rrd`` (`TeamRecording`). The world process logs ``world_frame(snapshot)`` on each
sensing tick, through the tick hook of ``world.process``; each robot process logs its
``robot_frame`` after each step, through the step hook of ``agent.process`` (`robot_hook`):
what that robot knows, its own pose from its observation and its peers' from their broadcasts
and its sensing. Every process closes (flushes) its part at the end, on SIGTERM and on SIGINT
(`recorder_for`, over ``rolecast.recording.recorder.recording``). Once every child has ended, the
launcher merges the parts into PATH.rrd (``rerun rrd merge``) and removes them; if the merge
fails it keeps them, and says so in one warning line.

Nothing here imports rerun, nor ``rolecast.recording.recorder``, unless a process is asked to
record: robot processes import this module's light half only.
"""

from __future__ import annotations

import contextlib
import subprocess
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rolecast.recording.tools import RecordingError, merge

if TYPE_CHECKING:
    from agent.engine import RoleEngine, StepResult
    from agent.process import StepHook
    from netem.net import Netem
    from rolecast.recording.recorder import Recorder
    from scenarios.schema import Scenario
    from wire.body import Observation

Say = Callable[[str], None]
Point = tuple[float, float]


def new_recording_id() -> str:
    """A fresh recording id for one team run (the launcher's choice)."""
    return str(uuid.uuid4())


def default_recording_id(team: str, seed: int) -> str:
    """The id a hand-started process uses without --recording-id: the same for one team and
    seed on every host, so parts recorded without a launcher still merge into one run."""
    return f"rolecast-{team}-seed-{seed}"


@dataclass(frozen=True)
class TeamRecording:
    """Where one team run's recording goes, and its per-process parts."""

    out: Path
    recording_id: str

    @property
    def parts_dir(self) -> Path:
        """The directory of the parts, beside the merged file."""
        return self.out.with_name(self.out.name + ".parts")

    def world_part(self) -> Path:
        """The world process's part."""
        return self.parts_dir / "world.rrd"

    def robot_part(self, robot: int) -> Path:
        """Robot `robot`'s part."""
        return self.parts_dir / f"robot-{robot}.rrd"

    def parts(self, robots: Sequence[int]) -> list[Path]:
        """Every part of a run of these robots, the world's first."""
        return [self.world_part(), *(self.robot_part(r) for r in robots)]

    def prepare(self, robots: Sequence[int]) -> None:
        """Make the parts' directory; remove parts an earlier run left (they would merge in)."""
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        for part in self.parts(robots):
            part.unlink(missing_ok=True)

    def finish(self, robots: Sequence[int], say: Say) -> Path | None:
        """Merge the parts into `out` and remove them; on failure keep them, warn in one line."""
        parts = [p for p in self.parts(robots) if p.exists()]
        missing = [p.name for p in self.parts(robots) if not p.exists()]
        if not parts:
            say(f"warning: no process wrote its recording; nothing to merge into {self.out}")
            return None
        try:
            merge(parts, self.out)
        except (RecordingError, OSError, subprocess.SubprocessError) as exc:
            say(f"warning: recording parts not merged ({exc}); kept in {self.parts_dir}")
            return None
        for part in parts:
            part.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # not empty: something else is in there; leave it
            self.parts_dir.rmdir()
        if missing:
            say(f"warning: no recording from {', '.join(missing)}; merged the others")
        say(f"recording: {self.out}")
        return self.out


@contextlib.contextmanager
def recorder_for(
    path: Path | None, recording_id: str, scenario: Scenario, url: str | None = None
) -> Iterator[Recorder | None]:
    """A recorder writing `path` and streaming to the rerun viewer at `url` (neither: no
    recording, and no rerun import), flushed on exit, SIGTERM and SIGINT."""
    if path is None and url is None:
        yield None
        return
    from rolecast.recording.recorder import Sinks, recording

    sinks = Sinks(path=path, url=url)
    with recording(sinks, scenario, recording_id=recording_id) as recorder:
        yield recorder


def known_poses(engine: RoleEngine, obs: Observation) -> dict[int, Point]:
    """Every robot's (x, y) as this robot knows it: broadcasts, then sensing, then its own."""
    poses = {p: (s.pose[0], s.pose[1]) for p, s in engine.peer_states.items()}
    poses.update({r.id: (r.pose[0], r.pose[1]) for r in obs.robots})
    poses[engine.robot] = (obs.pose[0], obs.pose[1])
    return poses


def robot_hook(recorder: Recorder, engine: RoleEngine, netem: Netem) -> StepHook:
    """The robot process's step hook: one `robot_frame` per step, as bench mode logs it."""
    from rolecast.recording.scene import LossWatch

    losses = LossWatch()  # this process's links are the ones into this robot

    def on_step(obs: Observation, result: StepResult) -> None:
        recorder.robot_frame(
            obs.t_s,
            engine.robot,
            engine.mode,
            result.outbox,
            known_poses(engine, obs),
            utility=recorder.scene.utility(engine, obs),
            path=recorder.scene.planned_path(engine, obs),
            lost_from=losses.new_losses(netem).get(engine.robot, ()),
        )

    return on_step
