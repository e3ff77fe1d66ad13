"""Cooperative manipulation (paper §5): the roles, their flows, and leader failover."""

from agent.tasks.manipulation.automaton import EXCHANGE_MESSAGES, NAME, build, initial_mode

__all__ = ["EXCHANGE_MESSAGES", "NAME", "build", "initial_mode"]
