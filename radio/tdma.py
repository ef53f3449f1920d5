"""TDMA with guaranteed time slots: the timing of a cluster's superframe.

A cluster controller owns a superframe of ``n_slots`` slots of ``slot_s`` each (960 symbols,
19.2 ms at 50 kbit/s), repeated back to back from ``start_s``; slot ``k`` of cycle ``c``
begins at ``start_s + (c * n_slots + k) * slot_s``. Which node uses which slot (uplink and
downlink in round robin, baseline or iterative order, relay hops) is the controller's
schedule; this module only turns slot numbers into exact emulated times, computed from the
indices so that slot boundaries never drift.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Superframe:
    """Slot times from slot indices, and back.

    Times are computed one way only, from the index: slot ``i`` (counted from ``start_s``
    across cycles, ``i = cycle * n_slots + slot``) begins at ``start_s + i * slot_s``. Going
    back, a time is never divided by a slot and floored alone: ``0.096 // 0.0192`` is 4.0,
    though 0.096 is where slot 5 begins. `slot_index` finds the index whose start, computed
    that same way, is the last at or before the time, so every time derived from an index maps
    back to it exactly.
    """

    start_s: float
    slot_s: float
    n_slots: int

    @property
    def period_s(self) -> float:
        """The control period t0: one whole superframe."""
        return self.n_slots * self.slot_s

    def slot_time(self, index: int) -> float:
        """When slot ``index`` (counted across cycles) begins."""
        return self.start_s + index * self.slot_s

    def slot_start(self, cycle: int, slot: int) -> float:
        return self.slot_time(cycle * self.n_slots + slot)

    def slot_end(self, cycle: int, slot: int) -> float:
        return self.slot_time(cycle * self.n_slots + slot + 1)

    def slot_index(self, t: float) -> int:
        """The slot running at time ``t``: the index i with slot_time(i) <= t < slot_time(i+1)."""
        i = int((t - self.start_s) // self.slot_s)  # a first guess, off by one at boundaries
        while self.slot_time(i + 1) <= t:
            i += 1
        while self.slot_time(i) > t:
            i -= 1
        return i

    def cycle_at(self, t: float) -> int:
        """The cycle (superframe repetition) running at time ``t``."""
        return self.slot_index(t) // self.n_slots

    def next_cycle(self, t: float, slot: int) -> int:
        """The first cycle (from 0) whose slot ``slot`` begins at or after ``t`` (where
        firmware that starts at ``t`` takes up its schedule)."""
        cycle = max(0, self.slot_index(t) // self.n_slots)
        while cycle > 0 and self.slot_start(cycle - 1, slot) >= t:
            cycle -= 1
        while self.slot_start(cycle, slot) < t:
            cycle += 1
        return cycle

    def next_slot_start(self, t: float) -> float:
        """The first slot boundary strictly after ``t`` (a relay forwards in the next slot)."""
        return self.slot_time(self.slot_index(t) + 1)


def wait_until(t: float, loop: asyncio.AbstractEventLoop | None = None) -> asyncio.Future[None]:
    """Sleep until emulated time ``t`` exactly (``asyncio.sleep(t - now)`` can miss by a ulp):
    ``await wait_until(t, loop)``. A future, not a coroutine: one object less per sleep.

    Firmware on the hot path passes its ``loop``: ``asyncio.get_running_loop()`` makes a
    ``getpid`` system call on every call in Python 3.11 (about 6% of a whole run)."""
    if loop is None:
        loop = asyncio.get_running_loop()
    future = loop.create_future()
    if t <= loop.time():
        future.set_result(None)  # awaited, a done future does not suspend
    else:
        loop.call_at(t, _wake, future)
    return future


def _wake(future: asyncio.Future) -> None:
    if not future.done():  # a cancelled sleeper stays cancelled
        future.set_result(None)
