"""Compose and run the relay example in bench mode: engines, lossy links, seeds, summary."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from agent.engine import RoleEngine
from agent.tasks import relay
from netem.faults import DEFAULT_LOSS_KINDS, LinkFaults, NetemConfig, loss_kinds_text
from netem.net import Netem
from rolecast.seeds import child_seed
from rolecast.sim.lockstep import Bench, BenchResult
from rolecast.sim.trace import exclusive_overlaps


@dataclass(frozen=True)
class RelayConfig:
    """A relay run: team size, faults and the exchange's timing, all in sim seconds."""

    robots: int = 4
    seed: int = 1
    loss_p: float = 0.0
    loss_kinds: tuple[str, ...] = DEFAULT_LOSS_KINDS  # the kinds loss_p applies to
    duplicate_p: float = 0.0
    reorder_p: float = 0.0
    loss_until_s: float | None = None
    hold_s: float = 1.0
    terms_max: int = 8
    dt_s: float = 0.1
    duration_s_max: float = 600.0


def build_bench(cfg: RelayConfig) -> Bench:
    """The engines and links of a relay run, seeded from cfg.seed."""
    ring = list(range(1, cfg.robots + 1))
    automaton = relay.build()
    params = {"ring": ring, "hold_s": cfg.hold_s, "terms_max": cfg.terms_max}
    engines = {}
    for robot in ring:
        mode, init_vars = relay.initial_mode(robot, ring)
        engines[robot] = RoleEngine(
            automaton,
            robot,
            ring,
            params,
            initial=mode,
            initial_vars=init_vars,
            seed=child_seed(cfg.seed, "robot", robot),
        )
    faults = LinkFaults(
        duplicate_p=cfg.duplicate_p,
        reorder_p=cfg.reorder_p,
        jitter_s=cfg.dt_s if cfg.reorder_p else 0.0,
    )
    lossy = {kind: replace(faults, loss_p=cfg.loss_p) for kind in cfg.loss_kinds}
    config = NetemConfig(faults, lossy, loss_until_s=cfg.loss_until_s)
    netem = Netem(config, child_seed(cfg.seed, "net"))
    return Bench("relay", engines, netem, cfg.dt_s)


def run(cfg: RelayConfig) -> tuple[BenchResult, dict[str, Any]]:
    """Run the relay until the last term is led (or time runs out); return the summary too."""
    bench = build_bench(cfg)

    def done(b: Bench) -> bool:
        terms = {r: e.vars["term"] for r, e in b.engines.items()}
        return relay.finished(b.modes(), terms, cfg.terms_max)

    result = bench.run(done, cfg.duration_s_max)
    return result, summarize(cfg, bench, result)


def summarize(cfg: RelayConfig, bench: Bench, result: BenchResult) -> dict[str, Any]:
    """The JSON summary of a run, with the safety check's verdict."""
    trace = result.trace
    overlaps = exclusive_overlaps(trace.initial, trace.transitions, ("Lead",), result.sim_time_s)
    leads = [c for c in trace.role_changes() if c[3] == "Lead"]
    return {
        "task": "relay",
        "completed": result.completed,
        "sim_time_s": round(result.sim_time_s, 6),
        "seed": cfg.seed,
        "robots": cfg.robots,
        "loss": cfg.loss_p,
        "loss_kinds": loss_kinds_text(cfg.loss_kinds),
        "leader_changes": len(leads),
        "two_leaders": len(overlaps),
        "role_changes": trace.role_changes(),
        **result.counters,
        "trace_hash": trace.digest(),
    }
