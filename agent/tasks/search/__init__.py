"""Cooperative search and transportation (paper §6): five roles, utility bidding, claims."""

from agent.tasks.search.automaton import NAME, build, initial_mode

__all__ = ["NAME", "build", "initial_mode"]
