"""Keep XLA's "Very slow compile?" banner off the user's terminal.

XLA's C++ runtime prints, on the process's file descriptor 2, a banner when a compilation takes
long (``slow_operation_alarm.cc``: "Very slow compile? If you want to file a bug, run with envvar
XLA_FLAGS=--xla_dump_to=/tmp/foo ..."). For the planning policies on a small CPU a compile of
tens of seconds is expected, so a new user should not be asked to file a bug. :func:`filtered`
routes descriptor 2 through a pipe for the duration of a command and drops the banner's lines,
printing one line of ours instead (once); everything else passes unchanged, line by line.
Spawned worker processes inherit the descriptor, so their banners are filtered too.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
from collections.abc import Iterator

#: Lines of the banner (the log prefix line, the text, the rows of asterisks).
BANNER = re.compile(rb"slow_operation_alarm|Very slow compile\?|^\s*\*{8,}\s*$")

NOTE = (
    b"note: XLA reports a slow compile; expected for the planning policies on a small CPU "
    b"(compiled once per configuration, then taken from the cache)\n"
)

_TTY: list[bool] = []


def stderr_is_tty() -> bool:
    """Whether the user's stderr is a terminal (also while :func:`filtered` is active)."""
    if _TTY:
        return _TTY[-1]
    return sys.stderr.isatty()


@contextlib.contextmanager
def filtered() -> Iterator[None]:
    """Filter the banner from descriptor 2 inside the block (a no-op where it cannot)."""
    try:
        sys.stderr.flush()
        original = os.dup(2)
        read_fd, write_fd = os.pipe()
    except OSError:
        yield
        return
    _TTY.append(os.isatty(original))
    noted = [False]

    def pump() -> None:
        buf = b""
        with os.fdopen(read_fd, "rb", buffering=0) as r:
            while True:
                chunk = r.read(65536)
                if not chunk:
                    break
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    _emit(line + b"\n")
        if buf:
            _emit(buf)

    def _emit(line: bytes) -> None:
        if BANNER.search(line):
            if not noted[0]:
                noted[0] = True
                os.write(original, NOTE)
            return
        os.write(original, line)

    thread = threading.Thread(target=pump, name="jaxmtt-stderr-filter", daemon=True)
    os.dup2(write_fd, 2)
    os.close(write_fd)
    thread.start()
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(original, 2)  # our write end is closed: the pump drains and ends at EOF ...
        # ... unless worker processes that are still exiting hold the pipe too: then the daemon
        # pump keeps forwarding their last lines (to ``original``, left open) instead of making
        # the command wait for them.
        thread.join(timeout=0.2)
        if not thread.is_alive():
            os.close(original)
        _TTY.pop()
