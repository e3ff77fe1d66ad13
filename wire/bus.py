"""The Bus protocol, its in-memory implementation, and the key-expression scheme.

Key expressions (``<team>`` comes from the scenario, so several teams can share a network)::

    rc/<team>/robot/<id>/state    periodic State broadcast of robot <id>
    rc/<team>/robot/<id>/event    Event and Ack messages *sent by* robot <id>
    rc/<team>/world/obs/<id>      Observation for robot <id>
    rc/<team>/world/cmd/<id>      Command from robot <id>
    rc/<team>/world/scene         scene snapshots for recorders and viewers
    rc/<team>/alive/<id>          liveliness token of robot <id>
    rc/<team>/alive/<id>/<inst>   liveliness token of one process running robot <id>

A robot subscribes to ``rc/<team>/robot/*/state`` and ``rc/<team>/robot/*/event`` and keeps the
events addressed to it or broadcast. Wildcards follow Zenoh: ``*`` matches one chunk, ``**`` any
number of chunks (including none).

``MemoryBus`` delivers synchronously, in subscription order, inside ``publish``: with no
threads and no clock it is deterministic, which is what bench mode needs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

Handler = Callable[[str, Any], None]


def state_key(team: str, robot: int | str) -> str:
    """Key of a robot's periodic state broadcasts."""
    return f"rc/{team}/robot/{robot}/state"


def event_key(team: str, robot: int | str) -> str:
    """Key of the events and acks a robot sends."""
    return f"rc/{team}/robot/{robot}/event"


def obs_key(team: str, robot: int | str) -> str:
    """Key of the world's observations for a robot."""
    return f"rc/{team}/world/obs/{robot}"


def cmd_key(team: str, robot: int | str) -> str:
    """Key of a robot's commands to the world."""
    return f"rc/{team}/world/cmd/{robot}"


def scene_key(team: str) -> str:
    """Key of the world's scene snapshots."""
    return f"rc/{team}/world/scene"


def instance_key(team: str, robot: int | str, instance: str) -> str:
    """Key of the token one process running robot `robot` declares (``*``: every such)."""
    return f"{alive_key(team, robot)}/{instance}"


def alive_key(team: str, robot: int | str) -> str:
    """Key of a robot's liveliness token."""
    return f"rc/{team}/alive/{robot}"


def key_matches(key_expr: str, key: str) -> bool:
    """True if `key` is matched by `key_expr` (``*`` one chunk, ``**`` any chunks)."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    return (head in ("*", chunks[0])) and _match(rest, chunks[1:])


class Subscription(Protocol):
    """A live subscription; close() stops delivery."""

    def close(self) -> None: ...


class Bus(Protocol):
    """Publish messages on keys; subscribe handlers by key expression."""

    def publish(self, key: str, msg: Any) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        """Deliver messages on key_expr to handler. ``wake=False``: the receiver need not be
        woken for them; they may wait until something else wakes it (a bus that always
        delivers at once ignores it)."""
        ...


@dataclass
class _MemorySubscription:
    bus: MemoryBus
    key_expr: str
    handler: Handler
    cache: dict[str, bool] = field(default_factory=dict)

    def close(self) -> None:
        self.bus.unsubscribe(self)

    def matches(self, key: str) -> bool:
        hit = self.cache.get(key)
        if hit is None:
            hit = self.cache[key] = key_matches(self.key_expr, key)
        return hit


class MemoryBus:
    """An in-process bus: publish calls every matching handler, in subscription order."""

    def __init__(self) -> None:
        self._subs: list[_MemorySubscription] = []
        # key -> the matching subscriptions, in subscription order; cleared when they change
        self._routes: dict[str, tuple[_MemorySubscription, ...]] = {}
        self.published = 0

    def publish(self, key: str, msg: Any) -> None:
        """Deliver msg to every subscription whose key expression matches key."""
        self.published += 1
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = tuple(s for s in self._subs if s.matches(key))
        # A snapshot, as before: subscriptions a handler makes or closes count from the next
        # publish on.
        for sub in route:
            sub.handler(key, msg)

    def subscribe(self, key_expr: str, handler: Handler, *, wake: bool = True) -> Subscription:
        """Register handler for keys matching key_expr (delivered at once: `wake` is moot)."""
        sub = _MemorySubscription(self, key_expr, handler)
        self._subs.append(sub)
        self._routes = {}
        return sub

    def unsubscribe(self, sub: _MemorySubscription) -> None:
        """Remove a subscription; closing twice is harmless."""
        if sub in self._subs:
            self._subs.remove(sub)
            self._routes = {}
