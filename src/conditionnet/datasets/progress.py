"""Progress of long commands where people look: a tqdm bar on a terminal, a line every few seconds elsewhere.

A carriage-return bar written into a CI log or a file turns into thousands of fragments; `progress(...)` gives
the same object to the caller either way (`update`, `set_postfix`, `close`, iteration, `with`), and prints
plain lines when the stream is not a terminal. `CONDITIONNET_PROGRESS` overrides the choice: `bar`, `lines`
or `off` (default `auto`).

Torch-free and import-light: generation, feature caching, imports, exports and validation all use it.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any

ENV_VAR = "CONDITIONNET_PROGRESS"
MODES = ("auto", "bar", "lines", "off")
#: seconds between two progress lines when the output is not a terminal
LINE_INTERVAL_S = 5.0


def progress_mode(stream: IO[str] | None = None, disable: bool = False) -> str:
    """`bar`, `lines` or `off` for output to `stream` (default stderr), after the environment override."""
    if disable:
        return "off"
    mode = os.environ.get(ENV_VAR, "auto").strip().lower() or "auto"
    if mode not in MODES:
        raise ValueError(f"{ENV_VAR}={mode!r} is not a progress mode; use one of {', '.join(MODES)}")
    if mode != "auto":
        return mode
    stream = stream if stream is not None else sys.stderr
    try:
        return "bar" if stream.isatty() else "lines"
    except (AttributeError, ValueError):  # closed or replaced streams
        return "lines"


def progress(
    iterable: Iterable | None = None,
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
    file: IO[str] | None = None,
    interval: float = LINE_INTERVAL_S,
    **bar_options: Any,
):
    """A progress reporter with tqdm's everyday interface, as a bar or as periodic lines (module docstring).

    `bar_options` go to tqdm only (e.g. `leave`, `smoothing`).
    """
    mode = progress_mode(file, disable)
    if mode == "bar":
        from tqdm.auto import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, file=file, **bar_options)
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    return LineProgress(iterable, total=total, desc=desc, unit=unit, file=file, interval=interval, quiet=mode == "off")


class LineProgress:
    """Counts like a tqdm bar and prints `desc: n/total unit (p%), rate, eta` at most every `interval` s."""

    def __init__(
        self,
        iterable: Iterable | None = None,
        *,
        total: int | None = None,
        desc: str = "",
        unit: str = "it",
        file: IO[str] | None = None,
        interval: float = LINE_INTERVAL_S,
        quiet: bool = False,
        clock=time.monotonic,
    ):
        self.iterable = iterable
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = 0
        self.postfix: dict[str, Any] = {}
        self._file = file
        self._interval = interval
        self._quiet = quiet
        self._clock = clock
        self._start = clock()
        self._last_line = self._start
        self._closed = False
        self.lines_written = 0

    def __iter__(self) -> Iterator:
        if self.iterable is None:
            raise TypeError("LineProgress without an iterable: call update() instead of iterating")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __len__(self) -> int:
        return int(self.total or 0)

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = self._clock()
        if now - self._last_line >= self._interval:
            self._emit(now)

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True, **kwargs: Any) -> None:
        self.postfix = {**(ordered_dict or {}), **kwargs}

    def set_description(self, desc: str, refresh: bool = True) -> None:
        self.desc = desc

    def refresh(self) -> None:
        """tqdm compatibility: lines are written on their own schedule."""

    def write(self, text: str) -> None:
        if not self._quiet:
            print(text, file=self._stream(), flush=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.n or self.total:
            self._emit(self._clock(), final=True)

    def line(self, now: float | None = None, final: bool = False) -> str:
        now = self._clock() if now is None else now
        elapsed = max(now - self._start, 1e-9)
        rate = self.n / elapsed
        count = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        parts = [f"{self.desc}: {count} {self.unit}" if self.desc else f"{count} {self.unit}"]
        if self.total:
            parts[0] += f" ({100.0 * self.n / self.total:.0f}%)"
        parts.append(f"{rate:.2f} {self.unit}/s")
        if final:
            parts.append(f"done in {_duration(elapsed)}")
        elif self.total and rate > 0:
            parts.append(f"eta {_duration((self.total - self.n) / rate)}")
        if self.postfix:
            parts.append(" ".join(f"{k}={v}" for k, v in self.postfix.items()))
        return ", ".join(parts)

    def _emit(self, now: float, final: bool = False) -> None:
        self._last_line = now
        if self._quiet:
            return
        print(self.line(now, final), file=self._stream(), flush=True)
        self.lines_written += 1

    def _stream(self) -> IO[str]:
        # looked up at write time: pytest and callers swap sys.stderr after the bar is made
        return self._file if self._file is not None else sys.stderr


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


__all__ = ["ENV_VAR", "LINE_INTERVAL_S", "LineProgress", "progress", "progress_mode"]
