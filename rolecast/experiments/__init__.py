"""Experiments: seeded sweeps over a parameter and their plots."""
