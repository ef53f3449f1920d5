import asyncio
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emu.kernel import clock
from radio.tdma import Superframe, wait_until


def test_slot_times_come_from_the_indices():
    frame = Superframe(0.0, 0.0192, 10)
    assert frame.period_s == pytest.approx(0.192)
    assert frame.slot_start(1000, 3) == 0.0 + (1000 * 10 + 3) * 0.0192  # not a running sum
    assert frame.slot_end(2, 9) == frame.slot_start(3, 0)
    assert frame.cycle_at(frame.slot_start(7, 5)) == 7


def test_the_boundaries_that_floor_division_gets_wrong():
    """Slot 5 begins at 5 x 0.0192 = 0.09599999999999999, and that // 0.0192 is 4.0."""
    frame = Superframe(0.0, 0.0192, 50)
    t5 = frame.slot_time(5)
    assert t5 == 5 * 0.0192 and t5 // 0.0192 == 4.0
    assert frame.slot_index(t5) == 5
    assert frame.next_slot_start(t5) == frame.slot_time(6)
    wrong = sum(
        int(frame.slot_time(k) // frame.slot_s) != k for k in range(100_000)
    )  # how often plain floor division misses
    assert wrong > 10_000
    assert all(frame.slot_index(frame.slot_time(k)) == k for k in range(100_000))


SUPERFRAMES = st.builds(
    Superframe,
    st.sampled_from([0.0, 0.0, 1.0, 12.345678, 1e-3]),
    st.sampled_from([0.0192, 0.0096, 0.02, 0.001 * 3.7, 19.2e-3 * 2]) | st.floats(1e-4, 1.0),
    st.integers(1, 2500),
)


@settings(max_examples=500, deadline=None)
@given(SUPERFRAMES, st.integers(0, 200_000), st.integers(0, 2499))
def test_slot_indices_and_times_invert_exactly(frame, cycle, slot):
    slot %= frame.n_slots
    t = frame.slot_start(cycle, slot)
    i = cycle * frame.n_slots + slot
    assert frame.slot_index(t) == i
    assert frame.cycle_at(t) == cycle
    assert frame.next_slot_start(t) == frame.slot_time(i + 1)
    if slot + 1 < frame.n_slots:
        assert frame.next_slot_start(t) == frame.slot_start(cycle, slot + 1)
    else:
        assert frame.next_slot_start(t) == frame.slot_start(cycle + 1, 0)
    # Inside the slot (strictly between its boundaries), the same slot.
    inside = math.nextafter(frame.slot_time(i + 1), -math.inf)
    assert frame.slot_index(inside) == i and frame.cycle_at(inside) == cycle
    assert frame.next_slot_start(inside) == frame.slot_time(i + 1)


@pytest.mark.parametrize("pass_loop", [False, True])
def test_wait_until_wakes_at_exactly_t(pass_loop):
    frame = Superframe(0.0, 0.0192, 7)
    targets = [frame.slot_start(c, k) for c in (1, 13, 999) for k in (0, 3, 6)]

    async def main():
        loop = asyncio.get_running_loop()
        seen = []
        for t in targets:
            await wait_until(t, loop if pass_loop else None)
            seen.append(loop.time())
        await wait_until(0.5, loop)  # in the past: returns at once
        seen.append(loop.time())
        return seen

    assert clock.run(main()) == [*targets, targets[-1]]


def test_a_cancelled_sleeper_stays_cancelled():
    async def main():
        loop = asyncio.get_running_loop()

        async def sleeper():
            await wait_until(10.0, loop)

        task = loop.create_task(sleeper())
        await asyncio.sleep(1.0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        await asyncio.sleep(20.0)  # the timer still fires, and must not touch the future
        return loop.time()

    assert clock.run(main()) == 21.0
