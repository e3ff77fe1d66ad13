"""Team mode's control traffic: its key expressions, the names of its reports, and usage().

Theory of operation
-------------------
Besides the task traffic (``wire.bus``), a team in separate processes needs a little control
traffic, and all of it travels as ordinary, validated wire messages, so the codec's limits
protect it like everything else:

``rc/<team>/ready/<id>``
    a liveliness token a robot declares once it has subscribed and sees all its peers; the
    world starts sim time when every expected robot's token is there.
``rc/<team>/alive/world``
    the world's liveliness token (robots use ``wire.bus.alive_key`` with their id).
``rc/<team>/robot/<id>/trace``
    ``Event`` reports from robot ``<id>`` to whoever builds the run's summary (the world):
    one per step's transitions (``transitions``: the step's, in order, up to
    ``TRANSITIONS_PER_REPORT`` a report) and per engine event, peer-loss notices, and a final
    report when the run ends. Reports never pass the lossy-link layer: they are the
    experiment's instrumentation, not robot-to-robot communication.
``rc/<team>/world/result``
    the world's ``Event`` named ``result`` once the run has ended (re-sent until every robot
    has answered with its final report, or a bound passes), and its ``resend`` requests for
    reports that did not arrive: the bus drops rather than blocks when a queue is full, so a
    burst of reports can lose some, and the final report's count tells the world which.

World and robots address reports with ``sender`` = robot id; the world is sender 0 (robot ids
start at 1). ``seq`` numbers a sender's reports from 1, so the collector can tell a gap.

Mirrored task state
-------------------
A task binding may name engine variables the world must see (``mirrored``); the world's
replica engines, never stepped, then follow the robots' live state. After a step in which the
robot's mode or any of those variables changed (and after its first step), the robot sends a
``task_state`` report, before its command, so a world that has a tick's commands has that
tick's states too (barring loss). Each report carries the whole mirrored state, so the newest
report (highest ``seq``) is the state: one that arrives late or twice is ignored.
``encode_state`` / ``decode_state`` give its data (a flat ``Mapping[str, Scalar]``):

``mode``
    the robot's active leaf mode;
``v:<name>``
    a bool, int, float or str variable, as it is (a str cut to ``STR_LEN_MAX``);
``n:<name>``
    a variable whose value is None (the item's value, True, means nothing);
``t<i>:<name>``
    piece ``i`` (from 0) of a tuple variable: its items in decimal (ints as ``str(int)``,
    floats as ``repr``, so ``"3"`` decodes to 3 and ``"3.0"`` to 3.0), joined by ``","``;
    an item never straddles two pieces, each piece is at most ``STR_LEN_MAX`` characters,
    and the empty tuple is the one piece ``""``. Joining the pieces in order with ``","``
    gives the whole tuple back.
"""

from __future__ import annotations

import time
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path

from wire.guard import key_id
from wire.messages import DATA_ITEMS_MAX, STR_LEN_MAX, Scalar

WORLD_ID = 0
WORLD = "world"

REPORT_TRANSITION = "transition"  # data: source, target, kind, reason
REPORT_TRANSITIONS = "transitions"  # a step's transitions in order: source<i>, target<i>, ...
TRANSITION_FIELDS = ("source", "target", "kind", "reason")
TRANSITIONS_PER_REPORT = DATA_ITEMS_MAX // len(TRANSITION_FIELDS)
REPORT_EVENT = "engine_event"  # data: kind, detail
REPORT_PEER_LOST = "peer_lost"  # data: peer, reason, wall_s
REPORT_PEER_BACK = "peer_back"  # data: peer, wall_s
REPORT_FINAL = "final"  # data: counters, and "n_reports" (this report's seq)
REPORT_SENT_BY_NAME = "sent_by_name"  # data: message name -> count
REPORT_LATENCY = "latency"  # data: histogram bucket index (str) -> count
REPORT_PHASE = "phase_"  # + a phase's name (agent.timeline.TickPhases): a histogram as latency's
REPORT_STATE = "task_state"  # data: encode_state(mode, mirrored variables)
RESULT = "result"  # data: end_reason, t_s
ROUTER_DROPS = "router_drops"  # from a secured team's router: data acl_denied (its count so far)
ROUTER_DROPS_MAX = 10**12  # a count beyond this is not believed
RESEND = "resend"  # from the world to one robot (dest): data "s<i>" -> report numbers to resend


MirrorValue = bool | int | float | str | tuple[float, ...] | None  # an engine variable's value


def transitions_data(rows: Sequence[Sequence[str]]) -> dict[str, Scalar]:
    """A ``transitions`` report's data: the (source, target, kind, reason) of each of `rows`
    (at most ``TRANSITIONS_PER_REPORT``), field and index in each key: ``source0``, ..."""
    if len(rows) > TRANSITIONS_PER_REPORT:
        raise ValueError(f"transitions: {len(rows)} rows, more than {TRANSITIONS_PER_REPORT}")
    data: dict[str, Scalar] = {}
    for i, row in enumerate(rows):
        for name, value in zip(TRANSITION_FIELDS, row, strict=True):
            data[f"{name}{i}"] = value[:STR_LEN_MAX]
    return data


def transitions_rows(data: Mapping[str, Scalar]) -> list[tuple[str, str, str, str]] | None:
    """The rows of a ``transitions`` report's data, in order; None unless it is exactly what
    ``transitions_data`` makes (every field of rows 0..n-1 a string, nothing else)."""
    n, extra = divmod(len(data), len(TRANSITION_FIELDS))
    if extra:
        return None
    rows = []
    for i in range(n):
        row = tuple(data.get(f"{name}{i}") for name in TRANSITION_FIELDS)
        if not all(type(v) is str for v in row):
            return None
        rows.append(typing.cast(tuple[str, str, str, str], row))
    return rows


def encode_state(mode: str, values: Mapping[str, MirrorValue]) -> dict[str, Scalar]:
    """A ``task_state`` report's data: the mode and the variables (see the module docstring).

    ValueError if a tuple holds something other than numbers, or the data would have more
    than ``DATA_ITEMS_MAX`` items.
    """
    data: dict[str, Scalar] = {"mode": mode}
    for name, value in values.items():
        if value is None:
            data[f"n:{name}"] = True
        elif isinstance(value, tuple):
            for i, piece in enumerate(_pieces([_item(name, x) for x in value])):
                data[f"t{i}:{name}"] = piece
        elif isinstance(value, str):
            data[f"v:{name}"] = value[:STR_LEN_MAX]
        else:
            data[f"v:{name}"] = value
    if len(data) > DATA_ITEMS_MAX:
        raise ValueError(f"task_state: {len(data)} items, more than {DATA_ITEMS_MAX}")
    return data


def decode_state(data: Mapping[str, Scalar]) -> tuple[str, dict[str, MirrorValue]]:
    """(mode, variables) from a ``task_state`` report's data; ValueError if it is malformed."""
    mode = data.get("mode")
    if type(mode) is not str:
        raise ValueError("task_state: no mode")
    values: dict[str, MirrorValue] = {}
    pieces: dict[str, dict[int, str]] = {}
    for key, raw in data.items():
        kind, _, name = key.partition(":")
        if kind == "v":
            values[name] = raw
        elif kind == "n":
            values[name] = None
        elif kind[:1] == "t" and kind[1:].isdigit() and type(raw) is str:
            pieces.setdefault(name, {})[int(kind[1:])] = raw
        elif key != "mode":
            raise ValueError(f"task_state: unknown item {key!r}")
    for name, parts in pieces.items():
        if sorted(parts) != list(range(len(parts))):
            raise ValueError(f"task_state: pieces of {name!r} missing")
        text = ",".join(parts[i] for i in range(len(parts)))
        values[name] = tuple(_number(x) for x in text.split(",")) if text else ()
    return mode, values


def _item(name: str, x: object) -> str:
    if type(x) is int or type(x) is bool:
        return str(int(x))
    if type(x) is float:
        return repr(x)
    raise ValueError(f"task_state: {name} holds {x!r}; a mirrored tuple holds numbers only")


def _pieces(items: list[str]) -> list[str]:
    pieces = [""]
    for item in items:
        if not pieces[-1]:
            pieces[-1] = item
        elif len(pieces[-1]) + 1 + len(item) <= STR_LEN_MAX:
            pieces[-1] += "," + item
        else:
            pieces.append(item)
    return pieces


def _number(text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        return float(text)  # ValueError if it is not a number either


def ready_key(team: str, robot: int | str) -> str:
    """Key of the token a robot declares once it is ready to start."""
    return f"rc/{team}/ready/{robot}"


TRACE_SUFFIX = "/trace"  # the last chunk of a robot's trace key (its reports' own lane)


def trace_key(team: str, robot: int | str) -> str:
    """Key of a robot's reports (transitions, events, counters) to the summary's builder."""
    return f"rc/{team}/robot/{robot}{TRACE_SUFFIX}"


def router_key(team: str) -> str:
    """Key of a secured team's router's counts (what its access control dropped)."""
    return f"rc/{team}/router/drops"


def result_key(team: str) -> str:
    """Key of the world's end-of-run result."""
    return f"rc/{team}/world/result"


def robot_of(key: str) -> int | None:
    """The robot id in a key like ``rc/<team>/<kind>/<id>[/...]``, or None (say, "world", or
    anything but plain ASCII digits: ``"²".isdigit()`` is true, ``int("²")`` raises)."""
    return key_id(key, 3)


def usage(cpu0_s: float, wall0_s: float) -> dict[str, Scalar]:
    """This process's CPU and wall seconds since (cpu0_s, wall0_s), and its memory in kB."""
    status = _proc_kb("status", ("VmRSS", "VmHWM"))  # Linux; elsewhere the figures are 0
    # PSS counts each shared page (libraries, Zenoh's code) as a share among its users.
    rollup = _proc_kb("smaps_rollup", ("Pss",))
    return {
        "cpu_s": round(time.process_time() - cpu0_s, 4),
        "wall_s": round(time.monotonic() - wall0_s, 4),
        "rss_kb": status.get("VmRSS", 0),
        "rss_peak_kb": status.get("VmHWM", 0),
        "pss_kb": rollup.get("Pss", 0),
    }


def _proc_kb(name: str, fields: tuple[str, ...]) -> dict[str, int]:
    try:
        text = Path(f"/proc/self/{name}").read_text(encoding="ascii")
    except OSError:
        return {}
    rows = (line.partition(":") for line in text.splitlines())
    return {key: int(v.split()[0]) for key, _, v in rows if key in fields}
