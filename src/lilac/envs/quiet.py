"""Native libraries that print to the process's standard output, kept off it."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def native_stdout_silenced() -> Iterator[None]:
    """Inside the block, what C code writes to file descriptor 1 goes nowhere (PyBullet prints its build time
    on import and ``argv[0]=`` on every connection, into any command that makes a Minitaur). Python's own
    ``sys.stdout`` is flushed first and is untouched otherwise; C's buffer is flushed before the descriptor is
    restored, so none of the native text comes out later either."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no descriptor 1 to protect (a daemon, an embedded interpreter)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        with contextlib.suppress(AttributeError, OSError):
            ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
