"""`rolecast team up`: a team as separate OS processes on one machine, and their teardown.

Theory of operation
-------------------
*Topology.* By default every process is a Zenoh peer on 127.0.0.1: the world listens on a
free port, each robot listens on a port the OS gives it as it binds and connects to the world,
and Zenoh's gossip meshes the robots (no multicast scouting). With ``router`` the
launcher also starts ``rolecast router`` and every process is a client of it, the shape of a
team spread over hosts.

*Children.* Each child runs in its own session (so its own process group): a Ctrl-C at the
terminal reaches only the launcher, which then stops the children in order. Children are told
the launcher's pid (``ROLECAST_PARENT_PID``) and ask the kernel to send them SIGTERM should the
launcher die without cleaning up (``die_with_parent``), so even a SIGKILLed launcher leaves no
team running. Robots run ``robot_nice`` steps below the launcher's CPU priority (10 by default),
their sessions' scheduling groups too (Linux's autogroup: otherwise each session is a group of
its own, and nice values only rank processes within a group): on a machine with fewer cores
than processes the world, which paces physics in real time, then gets the CPU first when it
wakes, instead of queueing behind the team it waits for.

*Teardown* (on success, failure, a crashed child, Ctrl-C, SIGTERM or SIGHUP, and at exit):
SIGTERM to every child's process group, up to ``stop_timeout_s`` for them to end, then SIGKILL
to whatever is left, and every child is reaped. A robot that crashes mid-run is reported and
the team goes on without it (its peers detect the loss, as they would on a real team); a world
or router that dies ends the run.

*Security* (``secure``): the launcher makes the team's keys (``rolecast.team.keys``) in the
run's temporary directory, removed at the end, or takes them from ``keys``; every child gets
``--keys`` and every endpoint is TLS (``wire.access``: mutual authentication on every link,
Zenoh's access control in every process).

*Recording* (``record``): the launcher chooses one recording id and gives every child its part
(``rolecast.recording.team``); after the teardown, when every child has flushed its part and
ended, it merges the parts into the one file asked for.

*Link cuts* (``cuts``): every robot is given each cut (``--cut A-B@T0:T1``) and drops, on
receive, what the robot at the other end of a cut link sends it in the window
(`rolecast.team.compose`). *Logs* (``log``): the children's output goes to that file (appended)
instead of the launcher's stderr.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from netem.faults import DEFAULT_LOSS_KINDS, loss_kinds_text
from wire.zenoh_bus import free_port

if TYPE_CHECKING:
    from rolecast.recording.team import TeamRecording
    from rolecast.team.compose import Cut

PARENT_ENV = "ROLECAST_PARENT_PID"
STOP_TIMEOUT_S = 3.0
POLL_S = 0.05
# The world paces physics in real time; when robots outnumber the cores it must get the CPU
# first, or every robot waits on a late tick. Robots are the team's workload: nice 10.
ROBOT_NICE = 10
PR_SET_PDEATHSIG = 1
AUTOGROUP = "/proc/self/autogroup"
# Robots listen on a port the OS picks as they bind (Zenoh's gossip tells their peers which):
# a port chosen here beforehand could be taken by another process's outgoing connection
# before a robot, started a moment later, binds it.
ROBOT_LISTEN = "tcp/127.0.0.1:0"
Say = Callable[[str], None]


class TeamFailure(RuntimeError):
    """The team could not run to the end (a child failed, a timeout)."""


def endpoint(port: int, scheme: str = "tcp") -> str:
    """A TCP (or, with `scheme` "tls", TLS) endpoint on the loopback interface."""
    return f"{scheme}/127.0.0.1:{port}"


def die_with_parent() -> None:
    """In a launched child: get SIGTERM when the launcher dies (Linux), and exit now if it has."""
    parent = os.environ.get(PARENT_ENV, "")
    if not parent.isdigit():
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != int(parent):  # the launcher died before prctl took effect
        sys.exit(1)


def _lower_priority(nice: int) -> None:
    """Run `nice` steps below the launcher, also where the kernel groups by session.

    With autogroup scheduling (Linux's default), every session is a scheduling group of its
    own and a process's nice value only orders it within its group: a child in a new session
    would compete with the world as an equal whatever its nice value. So the group (this
    child's alone) is given the same nice value.
    """
    with contextlib.suppress(OSError):
        value = os.nice(nice)
        with open(AUTOGROUP, "w") as group:
            group.write(str(value))


@dataclass
class Child:
    """One launched process."""

    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes]
    reported: bool = False

    @property
    def pid(self) -> int:
        """The child's pid (also its process group id)."""
        return self.proc.pid


@dataclass
class Supervisor:
    """Child processes, each in its own process group, and their teardown."""

    say: Say
    stop_timeout_s: float = STOP_TIMEOUT_S
    children: list[Child] = field(default_factory=list)
    log: Path | None = None  # the children's stdout and stderr, appended (default: our stderr)

    def spawn(self, name: str, argv: list[str], nice: int = 0) -> Child:
        """Start a child in a new session (`nice` steps below our CPU priority); its stdout
        goes to our stderr (fd 2), or both its stdout and stderr to `log`."""
        env = {**os.environ, PARENT_ENV: str(os.getpid())}
        log = self.log.open("ab") if self.log is not None else None
        try:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=2 if log is None else log,
                stderr=log,
                env=env,
                start_new_session=True,
                preexec_fn=(lambda: _lower_priority(nice)) if nice > 0 else None,
            )
        finally:
            if log is not None:
                log.close()  # the child has its own copy
        child = Child(name, argv, proc)
        self.children.append(child)
        self.say(f"started {name} (pid {proc.pid})")
        return child

    def newly_exited(self) -> list[Child]:
        """Children that have exited since the last call."""
        found = []
        for child in self.children:
            if not child.reported and child.proc.poll() is not None:
                child.reported = True
                found.append(child)
        return found

    @staticmethod
    def wait_ended(children: list[Child], timeout_s: float) -> bool:
        """Wait at most timeout_s for every one of children to end; True if they all did."""
        deadline = time.monotonic() + timeout_s
        while any(c.proc.poll() is None for c in children):
            if time.monotonic() > deadline:
                return False
            time.sleep(POLL_S)
        return True

    def teardown(self) -> None:
        """SIGTERM every group, wait a bounded time, SIGKILL the rest, reap everyone."""
        running = [c for c in self.children if c.proc.poll() is None]
        for child in running:
            _signal_group(child.pid, signal.SIGTERM)
        self.wait_ended(running, self.stop_timeout_s)
        for child in self.children:  # also the groups of children that already exited
            _signal_group(child.pid, signal.SIGKILL)
        for child in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(timeout=self.stop_timeout_s)


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


@contextlib.contextmanager
def signals_end_the_run() -> Any:
    """Turn SIGTERM and SIGHUP into SystemExit (SIGINT is KeyboardInterrupt), so finally runs."""

    def leave(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    old = {sig: signal.signal(sig, leave) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


@dataclass(frozen=True)
class TeamOptions:
    """What `rolecast team up` runs."""

    scenario: Path
    robots: int | None = None
    rtf: float = 1.0
    loss: float = 0.0
    seed: int = 1
    router: bool = False
    comm: str | None = None
    duration_s: float | None = None
    timeout_s: float | None = None
    probe: bool = False
    record: Path | None = None  # one rerun recording of the whole run (.rrd)
    rerun_url: str | None = None  # every process streams to this running rerun viewer
    robot_nice: int = ROBOT_NICE  # robots run this much below the world's CPU priority
    cuts: tuple[Cut, ...] = ()  # links cut between two robots over a sim-time window
    log: Path | None = None  # the children's output (default: the launcher's stderr)
    secure: bool = False  # mTLS and access control (keys made for the run unless `keys`)
    keys: Path | None = None  # a keys directory (rolecast team keys); implies secure
    auth: str = "tls"  # or "password" (Zenoh's user and password; needs the router)
    loss_kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS  # the message kinds `loss` applies to


def rolecast_argv(*args: str) -> list[str]:
    """The command line that runs `rolecast ARGS` with this interpreter."""
    return [sys.executable, "-m", "rolecast.cli", *args]


class Team:
    """The processes of one team-mode run; use as a context manager (it tears down)."""

    def __init__(self, opts: TeamOptions, ids: list[int], sim_s: float, say: Say) -> None:
        self.opts, self.say = opts, say
        self.all_ids = ids
        self.ids = ids[: opts.robots] if opts.robots else ids
        self.sim_s = sim_s
        self.supervisor = Supervisor(say, log=opts.log)
        self._dir = tempfile.TemporaryDirectory(prefix="rolecast-team-")
        self.summary_path = Path(self._dir.name) / "summary.json"
        self.world: Child | None = None
        self.router: Child | None = None
        self.robots: dict[int, Child] = {}
        self.endpoint = ""  # where another process joins the team (the world, or the router)
        self.keys: Path | None = None  # the keys directory of a secured team
        self.recording = _team_recording(opts.record)
        atexit.register(self.supervisor.teardown)  # should anything skip close()

    def __enter__(self) -> Team:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Tear every child down, remove the run's files, merge the recording (if asked)."""
        self.supervisor.teardown()
        atexit.unregister(self.supervisor.teardown)
        self._dir.cleanup()
        recording, self.recording = self.recording, None
        if recording is not None and self.world is not None:
            recording.finish(self.ids, self.say)

    def start(self) -> None:
        """Start the router (if asked), the world and the robots."""
        o = self.opts
        common = ["--seed", str(o.seed), "--loss", str(o.loss)]
        common += ["--loss-kinds", loss_kinds_text(o.loss_kinds)]
        common += ["--comm", o.comm] if o.comm else []
        if o.secure or o.keys is not None:
            self.keys = o.keys or self._make_keys()
            common += ["--keys", str(self.keys), "--auth", o.auth]
        world_net, robot_net = self._network()
        world = ["world", str(o.scenario), "--rtf", str(o.rtf), *common, *world_net]
        world += ["--robots", ",".join(map(str, self.ids)), "--summary", str(self.summary_path)]
        world += ["--duration", str(o.duration_s)] if o.duration_s else []
        rec = self.recording
        live = self._live_args()
        world += live
        if rec is not None:
            _prepare(rec, self.ids)
            world += _record_args(rec, rec.world_part())
        self.world = self.supervisor.spawn("world", rolecast_argv(*world, "--quiet"))
        expect = ["--expect", ",".join(map(str, self.ids))]
        expect += [arg for cut in o.cuts for arg in ("--cut", cut.arg())]
        for robot in self.ids:
            argv = ["robot", "--id", str(robot), str(o.scenario), "--rtf", str(o.rtf)]
            argv += [*common, *expect]
            argv += [*robot_net(), "--probe"] if o.probe else robot_net()
            argv += [] if rec is None else _record_args(rec, rec.robot_part(robot))
            argv += live
            self.robots[robot] = self.supervisor.spawn(
                f"robot {robot}", rolecast_argv(*argv), nice=o.robot_nice
            )

    def _live_args(self) -> list[str]:
        """``--rerun-url`` for every child, and one recording id (the recording's, if any) so
        that the viewer shows one run; a viewer that is not there is one warning line here,
        and no child tries it."""
        url = self.opts.rerun_url
        if url is None:
            return []
        from rolecast.recording.team import new_recording_id
        from rolecast.recording.tools import address_of, reachable

        address = address_of(url)
        if address is None or not reachable(address):
            self.say(f"warning: no rerun viewer at {url}; the run goes on without it")
            return []
        rec_id = self.recording.recording_id if self.recording else new_recording_id()
        return ["--rerun-url", url] + ([] if self.recording else ["--recording-id", rec_id])

    def _make_keys(self) -> Path:
        from rolecast.team.compose import resolved
        from rolecast.team.keys import KeysFailure, make_keys

        out = Path(self._dir.name) / "keys"
        try:
            make_keys(out, resolved(self.opts.scenario, self.opts.seed).team, self.all_ids)
        except (KeysFailure, OSError) as exc:
            raise TeamFailure(f"--secure: cannot make the team's keys: {exc}") from None
        self.say(f"made the team's keys in {out}")
        return out

    def _network(self) -> tuple[list[str], Callable[[], list[str]]]:
        scheme = "tcp" if self.keys is None or self.opts.auth != "tls" else "tls"
        if self.opts.router:
            router_ep = endpoint(free_port(), scheme)
            keys = [] if self.keys is None else ["--keys", str(self.keys), "--auth", self.opts.auth]
            self.router = self.supervisor.spawn(
                "router", rolecast_argv("router", "--listen", router_ep, *keys)
            )
            client = ["--mode", "client", "--connect", router_ep]
            self.endpoint = router_ep
            return client, lambda: client
        world_ep = endpoint(free_port(), scheme)
        self.endpoint = world_ep
        return ["--listen", world_ep], lambda: [
            "--listen", ROBOT_LISTEN, "--connect", world_ep,
        ]  # fmt: skip

    def poll(self) -> bool:
        """Report children that exited; True once the world has (TeamFailure if the router)."""
        for child in self.supervisor.newly_exited():
            self._exited(child)
        return self.world is not None and self.world.reported

    def wait(self) -> dict[str, Any]:
        """Wait (bounded) for the world to end the run; its summary."""
        timeout_s = self.opts.timeout_s or self.sim_s / self.opts.rtf + 120.0
        deadline = time.monotonic() + timeout_s
        while not self.poll():
            if time.monotonic() > deadline:
                raise TeamFailure(f"the run did not end within {timeout_s:.0f} s of wall time")
            time.sleep(POLL_S)
        return self.result()

    def result(self) -> dict[str, Any]:
        """The summary the world wrote, once the robots have had a moment to finish."""
        if not self.summary_path.exists():
            code = self.world.proc.returncode if self.world else None
            raise TeamFailure(f"the world exited with code {code} and no summary")
        self._let_robots_finish()
        summary: dict[str, Any] = json.loads(self.summary_path.read_text())
        return summary

    def _exited(self, child: Child) -> None:
        code = child.proc.returncode
        if child is self.router:
            raise TeamFailure(f"the router exited with code {code}")
        if child is not self.world and code != 0:
            self.say(f"{child.name} exited with code {code}; the team goes on without it")
        codes = [c.proc.poll() for c in self.robots.values()]
        failed = sorted({c for c in codes if c})
        world_running = self.world is not None and self.world.proc.poll() is None
        if world_running and codes and None not in codes and 0 not in codes:
            raise TeamFailure(f"every robot failed (exit codes {failed})")

    def _let_robots_finish(self, timeout_s: float = 5.0) -> None:
        Supervisor.wait_ended(list(self.robots.values()), timeout_s)


def _team_recording(out: Path | None) -> TeamRecording | None:
    if out is None:
        return None
    from rolecast.recording.team import TeamRecording, new_recording_id

    return TeamRecording(out, new_recording_id())


def _prepare(rec: TeamRecording, ids: list[int]) -> None:
    try:
        rec.prepare(ids)
    except OSError as exc:
        raise TeamFailure(f"--record: cannot write {rec.parts_dir}: {exc.strerror}") from None


def _record_args(rec: TeamRecording, part: Path) -> list[str]:
    return ["--record", str(part), "--recording-id", rec.recording_id]


def run_team(opts: TeamOptions, ids: list[int], sim_s: float, say: Say) -> dict[str, Any]:
    """Start the team, wait for the end, tear it all down; the summary."""
    with signals_end_the_run(), Team(opts, ids, sim_s, say) as team:
        team.start()
        return team.wait()
