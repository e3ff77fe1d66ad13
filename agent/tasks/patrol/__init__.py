"""Patrol: a loop of waypoints led by one Scout, the role reallocated by utility and exchanged."""

from agent.tasks.patrol.automaton import (
    DEFAULTS,
    NAME,
    SCOUT,
    WAIT,
    build,
    holder,
    initial_mode,
    utility,
)

__all__ = ["DEFAULTS", "NAME", "SCOUT", "WAIT", "build", "holder", "initial_mode", "utility"]
