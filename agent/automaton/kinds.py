"""The automaton model's enums and its error, apart so that validation can use them."""

from __future__ import annotations

import enum


class AutomatonError(ValueError):
    """An automaton declaration is inconsistent; the message names the mode or edge."""


class EdgeKind(enum.Enum):
    """How an edge changes roles (paper §3.1), or a self-transition."""

    ALLOCATION = "allocation"
    REALLOCATION = "reallocation"
    EXCHANGE = "exchange"
    SELF = "self"


class VarKind(enum.Enum):
    """Discrete variables change only by resets; continuous ones also by their rate."""

    DISCRETE = "discrete"
    CONTINUOUS = "continuous"
