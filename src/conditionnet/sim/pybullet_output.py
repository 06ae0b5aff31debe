"""Keep PyBullet's C-level prints (which bypass `sys.stdout`) out of progress bars and logs."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


def _flush_c_stdio() -> None:
    """Flush C stdio buffers: with a pipe for stdout, printf output waits there until a later flush."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - non-glibc platforms
        pass


@contextlib.contextmanager
def suppress_c_output(stderr: bool = False) -> Iterator[None]:
    """Send file descriptor 1 (and 2 if `stderr`) to /dev/null for the duration.

    PyBullet prints its build time on import (to stderr) and plugin/renderer chatter on connect
    (stdout), straight from C; Python-level redirection cannot catch either.
    """
    streams = [sys.stdout] + ([sys.stderr] if stderr else [])
    fds = []
    for stream in streams:
        try:
            fds.append(stream.fileno())
        except (AttributeError, ValueError, OSError):
            pass  # pytest capture or a notebook: no real fd to protect
    if not fds:
        yield
        return
    for stream in streams:
        stream.flush()
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()
        for stream in streams:
            try:
                stream.flush()
            except Exception:  # pragma: no cover - a broken stream must not mask the real error
                pass
        for fd, old in zip(fds, saved):
            os.dup2(old, fd)
            os.close(old)
        os.close(devnull)


def suppress_c_stdout() -> contextlib.AbstractContextManager:
    return suppress_c_output(stderr=False)
