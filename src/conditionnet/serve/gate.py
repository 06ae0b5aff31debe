"""One inference at a time, newest frame first (the monitor's real-time rule, for requests).

A job arriving while the model is busy waits in a slot keyed by its stream. A newer job for the same key
takes the slot and the waiting one is answered `DROPPED` at once: a stream is always judged on its newest
frame and nothing queues without bound (one slot per stream, at most `max_waiting` other slots). Slots are
served in arrival order; the jobs run on one worker thread, so whatever they touch (the streams' monitors)
is used by one thread only.
"""

from __future__ import annotations

import asyncio
import itertools
from collections import OrderedDict
from collections.abc import Callable, Hashable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

DROPPED = "dropped"  # superseded by a newer frame of the same stream
BUSY = "busy"  # every waiting slot taken


class NewestFrameGate:
    def __init__(self, max_waiting: int = 4):
        self.max_waiting = int(max_waiting)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="conditionnet-serve")
        self._busy = False
        self._waiting: OrderedDict[tuple, asyncio.Future] = OrderedDict()
        self._unkeyed = itertools.count()
        self.dropped = 0
        self.refused = 0
        self.completed = 0

    @property
    def busy(self) -> bool:
        return self._busy

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    async def run(self, fn: Callable[[], Any], key: Hashable | None = None):
        """fn's result, or DROPPED (a newer job of `key` replaced this one) or BUSY (no slot left).

        Jobs without a key (single requests) never replace each other and wait in at most `max_waiting`
        slots; keyed jobs (stream frames) hold one slot per key."""
        if not self._busy and not self._waiting:
            return await self._execute(fn)
        if key is None:
            if self._unkeyed_waiting() >= self.max_waiting:
                self.refused += 1
                return BUSY
            slot: tuple = ("unkeyed", next(self._unkeyed))
        else:
            slot = ("stream", key)
            old = self._waiting.pop(slot, None)
            if old is not None and not old.done():
                old.set_result(DROPPED)
        fut = asyncio.get_running_loop().create_future()
        self._waiting[slot] = fut
        try:
            granted = await fut
        except asyncio.CancelledError:
            self._forget(slot, fut)
            raise
        if granted is DROPPED:
            self.dropped += 1
            return DROPPED
        return await self._execute(fn)

    def _unkeyed_waiting(self) -> int:
        return sum(1 for k in self._waiting if k[0] == "unkeyed")

    def _forget(self, slot, fut: asyncio.Future) -> None:
        """A waiting client went away: free its slot, or pass the turn on if it had just been granted."""
        if self._waiting.get(slot) is fut:
            del self._waiting[slot]
        elif fut.done() and not fut.cancelled() and fut.result() is not DROPPED:
            self._release()

    async def _execute(self, fn):
        self._busy = True
        try:
            return await asyncio.get_running_loop().run_in_executor(self._pool, fn)
        finally:
            self.completed += 1
            self._release()

    def _release(self) -> None:
        while self._waiting:
            _, fut = self._waiting.popitem(last=False)
            if not fut.done():
                fut.set_result(True)  # the turn passes on: _busy stays set
                return
        self._busy = False

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
