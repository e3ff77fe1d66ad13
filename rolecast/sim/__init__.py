"""Bench mode: the lockstep runner, runs with a world, the relay run, traces and seeds."""
