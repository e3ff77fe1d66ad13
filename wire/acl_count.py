"""What Zenoh's access control drops in this process, counted.

Theory of operation
-------------------
Zenoh's access control drops a message it denies inside the receiving node, on the link the
message arrived by, and the Python API has no counter of it. What Zenoh does do is log each
message an interceptor drops (``Msg intercepted!``, at trace level, target
``zenoh::net::routing::interceptor``; access control is the only interceptor a team
configures) to its stdout. A secured process turns on that one log line and nothing else of
Zenoh's (`LOG_FILTER`), passes its stdout through a pipe, counts those lines and forwards every
other byte unchanged, in order. A message let through logs nothing, so an unattacked team pays
nothing for the count. ``RUST_LOG``, when set, replaces the filter (Zenoh's own rule); what
it lets through is then counted and forwarded the same way.

One counter per process (Zenoh's log is per process); `start` once, before the session opens.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import sys
import threading
from collections.abc import Callable

MARK = b"Msg intercepted!"
# One of Zenoh's drop lines, from its time stamp (colour codes or not) to its end: a line of
# our own not ended when Zenoh wrote its own stays, and goes on after it.
LOG_LINE = re.compile(
    rb"(?:\x1b\[[0-9;]*m)?\d{4}-\d\d-\d\dT[^\n]*?" + re.escape(MARK) + rb"[^\n]*\n"
)
INTERCEPTOR = "zenoh::net::routing::interceptor"
LOG_FILTER = f"off,{INTERCEPTOR}=trace,{INTERCEPTOR}::access_control=off"  # that line alone
READ_BYTES = 65536


class _Counter:
    def __init__(self) -> None:
        self.denied = 0
        self._started = False
        self._saved_fd = -1
        self._write_fd = -1
        self._thread: threading.Thread | None = None

    def start(self, init_log: Callable[[str], None]) -> bool:
        """Count from now on; False if stdout cannot be passed through a pipe (then not)."""
        if self._started:
            return True
        try:
            sys.stdout.flush()
            saved = os.dup(1)
            read_fd, write_fd = os.pipe()
            os.dup2(write_fd, 1)
        except (OSError, ValueError, AttributeError):
            return False
        self._started, self._saved_fd, self._write_fd = True, saved, write_fd
        self._thread = threading.Thread(target=self._pump, args=(read_fd,), name="acl-count")
        self._thread.daemon = True
        self._thread.start()
        init_log(LOG_FILTER)
        atexit.register(self.stop)
        return True

    def _pump(self, read_fd: int) -> None:
        """Forward what reaches stdout, counting (and keeping back) Zenoh's drop lines; a line
        not ended yet waits for its end (or the pipe's)."""
        rest = b""
        while True:
            try:
                chunk = os.read(read_fd, READ_BYTES)
            except OSError:
                break
            if not chunk:
                break
            data = self._strip(rest + chunk)
            cut = data.rfind(b"\n") + 1
            if cut:
                self._forward(data[:cut])
            rest = data[cut:]
        if rest:
            self._forward(rest)
        os.close(read_fd)

    def _strip(self, data: bytes) -> bytes:
        """`data` without Zenoh's complete drop lines, which are counted."""
        if MARK not in data:
            return data
        data, found = LOG_LINE.subn(b"", data)
        self.denied += found
        if MARK in data:  # a format of RUST_LOG's choosing: such a line is all Zenoh's
            lines = data.split(b"\n")
            ended = [line for line in lines[:-1] if MARK not in line]
            self.denied += len(lines) - 1 - len(ended)
            data = b"".join(line + b"\n" for line in ended) + lines[-1]
        return data

    def _forward(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody reads our stdout any more
            os.write(self._saved_fd, data)

    def stop(self) -> None:
        """Put stdout back and forward what is still in the pipe (at exit, too)."""
        if not self._started or self._thread is None:
            return
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        with contextlib.suppress(OSError):
            os.dup2(self._saved_fd, 1)
            os.close(self._write_fd)
        self._thread.join(timeout=2.0)
        self._thread = None


_COUNTER = _Counter()


def start(init_log: Callable[[str], None]) -> bool:
    """Count the messages Zenoh's access control drops in this process (see the module);
    `init_log(filter)` turns Zenoh's log on (``zenoh.init_log_from_env_or``: `wire.zenoh_bus`
    is where zenoh is imported)."""
    return _COUNTER.start(init_log)


def denied() -> int:
    """Messages Zenoh's access control dropped in this process since `start`."""
    return _COUNTER.denied
