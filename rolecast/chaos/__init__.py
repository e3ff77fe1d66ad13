"""Simulation testing of the mechanism (FoundationDB's simulator, TigerBeetle's VOPR), in bench
mode: seeded scenarios and faults, safety checked under chaos, liveness after the faults heal.

Theory of operation
-------------------
From one root seed S, run i (`case.Case`) draws from child seeds of (S, "chaos", i):

1. *a scenario* of a family (`generate`: ``gen_manipulation``, ``gen_search``,
   ``gen_patrol``), an ordinary scenario file that `scenarios.load` validates, written by
   `rolecast scenario generate FAMILY --seed N`; each generator states the feasibility it
   checks;
2. *a fault schedule* (`faults`): loss per message kind (Bernoulli, Gilbert–Elliott bursts),
   delay and jitter, duplication, reordering and partitions, all healing at one time; a robot
   killed (tasks with failover) or paused for a window (SIGSTOP/SIGCONT), given to
   `rolecast.sim.world_run.run` as ``netem``, ``kill`` and ``pause``;
3. *the run*, judged (`invariants`): safety from the trace, the task log and the summary
   (never two robots in one exclusive role, never two leaders of one search object, the
   search task's own checks, no box dropped); liveness: the task completes within the
   family's bound after the last fault healed, unless a kill left too few robots (exempt).
   A failing run is rerun without faults, to tell the mechanism's failures from scenarios the
   team cannot do at all.

A failure is shrunk (`shrink`): faults dropped one at a time, then robots, while it still
fails; every failure prints the command that replays it (``rolecast chaos --replay S:i``,
with ``--drop`` and ``--robots`` for the shrunk case). A batch (`batch`) writes one CSV row per
run, resumable, through `rolecast.experiments.sweep`'s executor; `report` sums the rows and
`render` prints them. Nothing here is imported by the mechanism: only `rolecast.cli` imports
this package.

Team mode (``rolecast chaos --team``: `team`, `team_faults`, `team_batch`) runs run i's
scenario (manipulation or patrol) as a real team of processes over Zenoh instead, with faults
on the processes (a robot stopped with SIGSTOP and resumed with SIGCONT, a robot killed with
SIGKILL) and a cut link between two robots (``rolecast robot --cut``), and judges the world's
summary by the same invariants where a summary has them; one team at a time, not shrunk.
"""
