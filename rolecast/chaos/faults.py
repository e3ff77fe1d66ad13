"""A run's fault schedule: network faults that heal at ``heal_s``, partitions, and process
faults (a robot killed, a robot paused), drawn from one seed; and the same schedule as the
pieces the shrinker can drop one at a time ("atoms").

*Network.* Each message kind (``state``, ``event``, ``ack``) gets its own Bernoulli loss and,
maybe, a Gilbert–Elliott burst chain, the kind's long-run loss capped at ``loss_max``; delay
with jitter, duplication and reordering apply to every kind alike. Every network fault stops
at ``heal_s`` (``NetemConfig.loss_until_s``). A partition is a sim-time window in which the
links between one side and the rest drop everything (one robot, a split of the team, or every
link); ``netem`` has faults per link *or* per kind, so a cut link carries the ``event`` kind's
faults for every kind, outside its windows too.

*Processes.* Manipulation and search may lose a robot for good (``kill``: the task's failover
is under test); every family may pause one robot for a window (SIGSTOP and SIGCONT; its peers
declare it lost after team mode's heartbeat deadline, see `rolecast.sim.world_run`). A paused
robot is never the killed one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from random import Random

from netem.faults import PEER_KINDS, FaultsKey, GilbertElliott, LinkFaults, NetemConfig
from rolecast.chaos.model import Generated, r2
from wire.messages import Event, State

KILL_FAMILIES = ("manipulation", "search")  # tasks with failover (README: Team mode, Failures)
PAUSE_MAX_S = 6.0  # the longest pause drawn by default (`--pause-max`: team mode's reach 36 s)
Burst = tuple[float, float, float]  # (p_good_to_bad, p_bad_to_good, loss_bad)


@dataclass(frozen=True)
class Partition:
    """Links between `side` and the other robots drop everything in [start_s, end_s); an empty
    side cuts every link."""

    start_s: float
    end_s: float
    side: tuple[int, ...] = ()
    n: int = 1  # its number in the drawn plan (the atom ``partition.<n>``), kept when others go

    def cuts(self, src: int, dst: int) -> bool:
        """True if the partition cuts the link src -> dst."""
        return not self.side or ((src in self.side) != (dst in self.side))


@dataclass(frozen=True)
class FaultPlan:
    """Everything that goes wrong in one run."""

    heal_s: float
    loss: dict[str, float] = field(default_factory=dict)  # kind -> Bernoulli loss
    burst: dict[str, Burst] = field(default_factory=dict)  # kind -> Gilbert–Elliott chain
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_p: float = 0.0
    reorder_p: float = 0.0
    reorder_delay_s: float = 0.05
    partitions: tuple[Partition, ...] = ()
    kill: tuple[int, float] | None = None  # (robot, t_s)
    pause: tuple[int, float, float] | None = None  # (robot, start_s, end_s)

    def network(self) -> bool:
        """True if any network fault is scheduled."""
        return bool(
            self.loss
            or self.burst
            or self.delay_s
            or self.jitter_s
            or self.duplicate_p
            or self.reorder_p
            or self.partitions
        )

    def last_fault_s(self) -> float:
        """When the last fault has healed (a kill never heals: its time)."""
        times = [self.heal_s] if self.network() else [0.0]
        times += [p.end_s for p in self.partitions]
        times += [self.kill[1]] if self.kill else []
        times += [self.pause[2]] if self.pause else []
        return max(times)


def _kind_loss(rng: Random, loss_max: float) -> tuple[float | None, Burst | None]:
    """One kind's Bernoulli loss and burst chain (or None), long-run loss at most loss_max;
    the same count of draws whatever comes out, so later draws do not shift."""
    chain = GilbertElliott(
        r2(rng.uniform(0.01, 0.08)), r2(rng.uniform(0.2, 0.6)), 0.0, r2(rng.uniform(0.5, 1.0))
    )
    bursty = rng.random() < 0.25 and chain.stationary_loss_p() <= loss_max
    bad_p = chain.stationary_loss_p() if bursty else 0.0
    room = 1.0 - (1.0 - loss_max) / (1.0 - bad_p)  # Bernoulli loss allowed on top
    loss_p = r2(rng.uniform(0.0, room) * 0.99)
    lossy = rng.random() < 0.6 and loss_p > 0.0
    burst = (chain.p_good_to_bad, chain.p_bad_to_good, chain.loss_bad) if bursty else None
    return (loss_p if lossy else None), burst


def draw(
    gen: Generated, seed: int, loss_max: float = 0.3, pause_max: float = PAUSE_MAX_S
) -> FaultPlan:
    """The fault schedule of seed for a generated scenario (its team and time scale); a pause
    lasts 0.3 s to `pause_max` (the draws are the same whatever it is, only scaled)."""
    rng = Random(seed)
    team = list(range(1, gen.team + 1))
    heal_s = r2(min(120.0, max(5.0, rng.uniform(0.2, 0.8) * gen.estimate_s)))
    loss: dict[str, float] = {}
    burst: dict[str, Burst] = {}
    for kind in PEER_KINDS:
        loss_p, chain = _kind_loss(rng, loss_max)
        if loss_p is not None:
            loss[kind] = loss_p
        if chain is not None:
            burst[kind] = chain
    delayed, duplicated, reordered = (rng.random() < 0.3 for _ in range(3))
    delay_s, jitter_s = r2(rng.uniform(0.0, 0.05)), r2(rng.uniform(0.0, 0.1))
    dup_p, reorder_p = r2(rng.uniform(0.0, 0.1)), r2(rng.uniform(0.0, 0.2))
    reorder_s = r2(rng.uniform(0.05, 0.3))
    count = rng.choice((0, 0, 0, 1, 1, 2))
    partitions = tuple(_partition(rng, team, heal_s, i + 1) for i in range(count))
    killed = rng.random() < 0.2 and gen.family in KILL_FAMILIES
    kill = (rng.choice(team), r2(rng.uniform(1.0, heal_s))) if killed else None
    paused = rng.random() < 0.3
    victim = rng.choice([r for r in team if kill is None or r != kill[0]])
    start_s, length_s = r2(rng.uniform(1.0, heal_s)), r2(rng.uniform(0.3, pause_max))
    return FaultPlan(
        heal_s,
        loss,
        burst,
        delay_s if delayed else 0.0,
        jitter_s if delayed else 0.0,
        dup_p if duplicated else 0.0,
        reorder_p if reordered else 0.0,
        reorder_s,
        partitions,
        kill,
        (victim, start_s, r2(start_s + length_s)) if paused else None,
    )


def _partition(rng: Random, team: list[int], heal_s: float, n: int) -> Partition:
    start_s = r2(rng.uniform(0.0, max(0.0, heal_s - 0.5)))
    end_s = r2(min(heal_s, start_s + rng.uniform(0.5, 8.0)))
    kind = rng.choice(("one", "split", "all"))
    if kind == "one":
        side: tuple[int, ...] = (rng.choice(team),)
    elif kind == "split":
        shuffled = rng.sample(team, len(team))
        side = tuple(sorted(shuffled[: max(1, len(team) // 2)]))
    else:
        side = ()
    return Partition(start_s, max(end_s, r2(start_s + 0.1)), side, n)


# -- atoms: what the shrinker drops ------------------------------------------------------------


def atoms(plan: FaultPlan) -> list[str]:
    """The plan's droppable pieces, process faults first."""
    out = ["kill"] if plan.kill else []
    out += ["pause"] if plan.pause else []
    out += [f"partition.{p.n}" for p in plan.partitions]
    out += [f"burst.{k}" for k in PEER_KINDS if k in plan.burst]
    out += [f"loss.{k}" for k in PEER_KINDS if k in plan.loss]
    out += ["delay"] if plan.delay_s or plan.jitter_s else []
    out += ["duplicate"] if plan.duplicate_p else []
    out += ["reorder"] if plan.reorder_p else []
    return out


ATOM_NAMES = (
    "all",
    "kill",
    "pause",
    "partition.N",
    *(f"{a}.{k}" for a in ("burst", "loss") for k in PEER_KINDS),
    "delay",
    "duplicate",
    "reorder",
)


def check_atoms(names: list[str]) -> None:
    """ValueError naming an atom that no plan has."""
    for name in names:
        base = name.split(".")[0]
        ok = name in ATOM_NAMES or (base == "partition" and name[10:].isdigit())
        if not ok:
            raise ValueError(f"--drop: unknown fault {name!r}; faults: {', '.join(ATOM_NAMES)}")


def drop(plan: FaultPlan, names: tuple[str, ...]) -> FaultPlan:
    """The plan without the named atoms (names a plan does not have are ignored; "all": no
    fault at all)."""
    if "all" in names:
        return FaultPlan(plan.heal_s)
    gone = set(names)
    parts = tuple(p for p in plan.partitions if f"partition.{p.n}" not in gone)
    keep = "delay" not in gone
    return replace(
        plan,
        loss={k: v for k, v in plan.loss.items() if f"loss.{k}" not in gone},
        burst={k: v for k, v in plan.burst.items() if f"burst.{k}" not in gone},
        delay_s=plan.delay_s if keep else 0.0,
        jitter_s=plan.jitter_s if keep else 0.0,
        duplicate_p=0.0 if "duplicate" in gone else plan.duplicate_p,
        reorder_p=0.0 if "reorder" in gone else plan.reorder_p,
        partitions=parts,
        kill=None if "kill" in gone else plan.kill,
        pause=None if "pause" in gone else plan.pause,
    )


def robots_named(plan: FaultPlan) -> set[int]:
    """The robots the plan's process faults name."""
    return {f[0] for f in (plan.kill, plan.pause) if f is not None}


def for_team(plan: FaultPlan, n: int) -> FaultPlan:
    """The plan for a team of robots 1..n: sides cut to the team, faults of others dropped."""
    parts = []
    for p in plan.partitions:
        side = tuple(r for r in p.side if r <= n)
        if side or not p.side:
            parts.append(replace(p, side=side))
    kill = plan.kill if plan.kill and plan.kill[0] <= n else None
    pause = plan.pause if plan.pause and plan.pause[0] <= n else None
    return replace(plan, partitions=tuple(parts), kill=kill, pause=pause)


# -- the plan as netem's config and as text ----------------------------------------------------


def kind_loss_p(plan: FaultPlan, kind: str) -> float:
    """A message kind's long-run loss while the faults last (Bernoulli on top of the chain)."""
    chain = plan.burst.get(kind)
    bad = GilbertElliott(chain[0], chain[1], 0.0, chain[2]).stationary_loss_p() if chain else 0.0
    return r2(1.0 - (1.0 - plan.loss.get(kind, 0.0)) * (1.0 - bad))


def state_loss_p(plan: FaultPlan) -> float:
    """The state kind's long-run loss (team mode sizes its heartbeat deadline by it)."""
    return kind_loss_p(plan, State.TYPE)


def _kind_faults(plan: FaultPlan, kind: str) -> LinkFaults:
    chain = plan.burst.get(kind)
    return LinkFaults(
        loss_p=plan.loss.get(kind, 0.0),
        burst=GilbertElliott(chain[0], chain[1], 0.0, chain[2]) if chain else None,
        delay_s=plan.delay_s,
        jitter_s=plan.jitter_s,
        duplicate_p=plan.duplicate_p,
        reorder_p=plan.reorder_p,
        reorder_delay_s=plan.reorder_delay_s,
    )


def netem_config(plan: FaultPlan, team: list[int]) -> NetemConfig:
    """The plan's network faults as netem's config for this team."""
    per_kind = {kind: _kind_faults(plan, kind) for kind in PEER_KINDS}
    per_link: dict[FaultsKey, LinkFaults] = {}
    for src in team:
        for dst in team:
            windows = [
                (p.start_s, p.end_s) for p in plan.partitions if src != dst and p.cuts(src, dst)
            ]
            if windows:
                per_link[(src, dst)] = replace(per_kind[Event.TYPE], partitions=tuple(windows))
    until = plan.heal_s if plan.network() else None
    return NetemConfig(LinkFaults(), per_kind, per_link, loss_until_s=until)


def kinds(plan: FaultPlan) -> list[str]:
    """The kinds of fault in the plan: loss, burst, delay, duplicate, reorder, partition,
    kill, pause."""
    present = {
        "loss": bool(plan.loss),
        "burst": bool(plan.burst),
        "delay": bool(plan.delay_s or plan.jitter_s),
        "duplicate": bool(plan.duplicate_p),
        "reorder": bool(plan.reorder_p),
        "partition": bool(plan.partitions),
        "kill": plan.kill is not None,
        "pause": plan.pause is not None,
    }
    return [k for k, on in present.items() if on]


def describe(plan: FaultPlan) -> str:
    """One line: every fault of the plan."""
    parts = [f"loss.{k}={v:g}" for k, v in plan.loss.items()]
    parts += [f"burst.{k}=({a:g},{b:g},{c:g})" for k, (a, b, c) in plan.burst.items()]
    if plan.delay_s or plan.jitter_s:
        parts.append(f"delay={plan.delay_s:g}+U(0,{plan.jitter_s:g})s")
    if plan.duplicate_p:
        parts.append(f"duplicate={plan.duplicate_p:g}")
    if plan.reorder_p:
        parts.append(f"reorder={plan.reorder_p:g}/{plan.reorder_delay_s:g}s")
    for p in plan.partitions:
        side = "all" if not p.side else "{" + ",".join(map(str, p.side)) + "}"
        parts.append(f"partition.{p.n}={side}@[{p.start_s:g},{p.end_s:g})s")
    if plan.kill:
        parts.append(f"kill=robot {plan.kill[0]}@{plan.kill[1]:g}s")
    if plan.pause:
        parts.append(f"pause=robot {plan.pause[0]}@[{plan.pause[1]:g},{plan.pause[2]:g})s")
    heal = f"; network heals at {plan.heal_s:g}s" if plan.network() else ""
    return (" ".join(parts) or "no faults") + heal
