"""The medium against closed forms: PER of uncoded frames, coding gain, interference."""

import asyncio
import math

import numpy as np
import pytest

from emu.kernel import clock
from emu.kernel.streams import RandomStreams
from radio.channel import LinkBudget
from radio.error_model import ber_bfsk_noncoherent, ebn0_from_sinr
from radio.mac import data_frame
from radio.medium import Medium, Radio
from radio.phy import SunFsk
from radio.sun_fsk import PhyConfig, encode_ppdu, ppdu_bits

NOISE = {"model": "thermal", "noise_figure_db": 10.0, "bandwidth_hz": 100e3}


def make_medium(loop, phy, *, fading="none", seed=1, shadowing=None):
    budget = LinkBudget.from_spec(
        carrier_hz=920e6,
        path_loss={"model": "log_distance", "exponent": 3.2, "excess_loss_db": 15.0},
        shadowing=shadowing or {"model": "none"},
        fading={"model": fading},
        noise=NOISE,
    )
    streams = RandomStreams(seed)
    medium = Medium(
        loop,
        phy=SunFsk(phy, bit_rate_bps=50_000, rx_fec=phy.fec if phy.fec != "none" else "nrnsc"),
        budget=budget,
        tx_power_dbm=10 * math.log10(250.0),
        link_rng=streams.generator,
    )
    return medium, streams


def distance_for_snr(medium, snr_db):
    """Distance at which the mean SNR is snr_db (log-distance inverted)."""
    budget = medium.budget
    for d in np.linspace(1, 3000, 300_000):
        if budget.mean_snr_db(medium.tx_power_dbm, d) <= snr_db:
            return float(d)
    raise AssertionError


def send_frames(phy, snr_db, frames, *, fading="none"):
    """PER of `frames` 32-octet PSDUs over a link at a fixed mean SNR."""
    received = []

    async def main():
        loop = asyncio.get_running_loop()
        medium, streams = make_medium(loop, phy, fading=fading)
        d = distance_for_snr(medium, snr_db)
        rx = Radio(medium, 1, (0.0, 0.0), 0, streams.generator("rx"), block=4096)
        tx = Radio(medium, 2, (d, 0.0), 0, streams.generator("tx"))
        rx.listen_always()
        rx.on_frame = lambda frame, event: received.append(frame.seq)
        payload = bytes(range(32 - 9 - phy.fcs_octets))
        for k in range(frames):
            loop.call_at(k * 0.02, tx.data_request, 1, payload)
        await asyncio.sleep(frames * 0.02 + 0.1)
        return medium

    medium = clock.run(main())
    return 1 - len(received) / frames, medium


def test_uncoded_per_follows_the_bit_error_rate():
    phy = PhyConfig(fec="none", whiten=True, fcs_octets=4)
    snr_db = 7.0
    per, medium = send_frames(phy, snr_db, 3000)
    ebn0 = ebn0_from_sinr(10 ** (snr_db / 10), 100e3, 50e3)
    ber = ber_bfsk_noncoherent(ebn0)
    # Bits that must arrive intact: SFD (16), PHR (16), PSDU (256); preamble errors are tolerated.
    expected = 1 - (1 - ber) ** (16 + 16 + 8 * 32)
    sigma = math.sqrt(expected * (1 - expected) / 3000)
    assert 0.1 < expected < 0.9
    assert per == pytest.approx(expected, abs=4 * sigma + 0.01)


def test_rate_half_coding_lowers_per_at_the_same_snr():
    snr_db = 6.5
    uncoded, _ = send_frames(PhyConfig(fec="none", whiten=True), snr_db, 600)
    coded, _ = send_frames(PhyConfig(fec="nrnsc", interleave=True, whiten=True), snr_db, 600)
    assert uncoded > 0.3
    assert coded < uncoded / 3


def two_transmitters(d_a, d_b, channel_b):
    phy = PhyConfig(fec="nrnsc")
    got = {}

    async def main():
        loop = asyncio.get_running_loop()
        medium, streams = make_medium(loop, phy)
        rx0 = Radio(medium, 1, (0.0, 0.0), 0, streams.generator("rx0"))
        rx1 = Radio(medium, 5, (0.0, 0.0), 1, streams.generator("rx1"))
        for rx in (rx0, rx1):
            rx.listen_always()
            rx.on_frame = lambda frame, event: got.setdefault(frame.src, event.sinr_db)
        a = Radio(medium, 2, (d_a, 0.0), 0, streams.generator("a"))
        b = Radio(medium, 3, (-d_b, 0.0), channel_b, streams.generator("b"))
        loop.call_at(0.0, a.data_request, 1, b"A" * 10)
        loop.call_at(0.0, b.data_request, 1 if channel_b == 0 else 5, b"B" * 10)
        await asyncio.sleep(0.1)
        return medium

    medium = clock.run(main())
    return got, medium


def test_the_weaker_of_two_overlapping_frames_is_lost():
    got, medium = two_transmitters(50.0, 300.0, channel_b=0)
    assert 2 in got and 3 not in got
    outcomes = medium.frames_lost
    assert outcomes == 1


def test_two_equal_overlapping_frames_are_both_lost():
    got, medium = two_transmitters(100.0, 100.0, channel_b=0)
    assert got == {}
    assert medium.frames_lost == 2


def test_orthogonal_channels_do_not_interfere():
    got, medium = two_transmitters(100.0, 100.0, channel_b=1)
    assert set(got) == {2, 3}
    assert medium.frames_lost == 0


def test_airtime_is_the_phy_length_at_the_symbol_rate():
    phy = PhyConfig(fec="nrnsc")
    ends = []

    async def main():
        loop = asyncio.get_running_loop()
        medium, streams = make_medium(loop, phy)
        tx = Radio(medium, 2, (10.0, 0.0), 0, streams.generator("a"))
        ends.append(tx.data_request(1, bytes(19)))

    clock.run(main())
    mpdu = data_frame(2, 1, 0x1234, 0, bytes(19), 4)
    assert len(mpdu) == 32
    assert ppdu_bits(32, phy) == 8 * len(encode_ppdu(mpdu, phy)) == 624
    assert ends[0] == pytest.approx(624 / 50_000)  # 12.48 ms of the 19.2 ms slot


def test_shadowing_is_drawn_once_per_link_and_is_symmetric():
    """Each link's shadowing is its own draw, kept, and the same both ways (reciprocity); over
    many links it has the scenario's 8 dB spread."""

    async def main():
        loop = asyncio.get_running_loop()
        shadowing = {"model": "log_normal", "sigma_db": 8.0}
        medium, streams = make_medium(loop, PhyConfig(), shadowing=shadowing)
        hub = Radio(medium, 1, (0.0, 0.0), 0, streams.generator("hub"))
        others = [
            Radio(medium, 2 + k, (100.0, 0.0), 0, streams.generator(f"r{k}")) for k in range(4000)
        ]
        mean = medium.budget.mean_rx_dbm(medium.tx_power_dbm, 100.0)
        db = [10 * math.log10(medium.mean_rx_mw(hub, r)) - mean for r in others]
        assert all(medium.mean_rx_mw(r, hub) == medium.mean_rx_mw(hub, r) for r in others[:50])
        assert medium.mean_rx_mw(hub, others[0]) == medium.mean_rx_mw(hub, others[0])
        assert np.std(db) == pytest.approx(8.0, rel=0.05) and abs(np.mean(db)) < 0.5
        # The draw depends on the link alone, not on the order links are first used.
        again, streams2 = make_medium(loop, PhyConfig(), shadowing=shadowing)
        a = Radio(again, 1, (0.0, 0.0), 0, streams2.generator("hub"))
        b = Radio(again, 2 + 7, (100.0, 0.0), 0, streams2.generator("r7"))
        assert again.mean_rx_mw(b, a) == medium.mean_rx_mw(hub, others[7])

    clock.run(main())


def test_a_radio_that_sends_hears_nothing_and_no_sinr_is_made_up():
    """Half duplex: a frame arriving while its receiver transmits is lost as such, with the
    link's mean power as RSS and no SINR (the receiver's own signal is not interference)."""
    events = []

    async def main():
        loop = asyncio.get_running_loop()
        medium, streams = make_medium(loop, PhyConfig())
        medium.observers.append(events.append)
        a = Radio(medium, 1, (0.0, 0.0), 0, streams.generator("a"))
        b = Radio(medium, 2, (50.0, 0.0), 0, streams.generator("b"))
        a.listen_always()
        b.listen_always()
        a.data_request(2, bytes(10))
        b.data_request(1, bytes(10))  # at the same instant: each is deaf to the other
        await asyncio.sleep(0.1)

    clock.run(main())
    assert [e.outcome for e in events] == ["half-duplex", "half-duplex"]
    for e in events:
        assert math.isnan(e.sinr_db) and -100 < e.rss_dbm < 0
        assert not e.overheard


def test_pan_scoped_radios_share_addresses_on_their_own_channels():
    """With addresses per PAN, two radios of address 1 on channels 0 and 1 are two radios: a
    frame to 1 on channel 1 reaches the one on channel 1 only, and a frame to a radio of
    channel 0 that is not listening is reported lost at that radio, not at its namesake."""
    phy = PhyConfig(fec="nrnsc")
    got: list[tuple[int, int]] = []
    events = []

    async def main():
        loop = asyncio.get_running_loop()
        medium, streams = make_medium(loop, phy)
        medium.pan_scoped = True
        houses = [Radio(medium, 1, (10.0 * c, 0.0), c, streams.generator(f"h{c}")) for c in (0, 1)]
        senders = [
            Radio(medium, 0xF000 + c, (10.0 * c, 5.0), c, streams.generator(f"c{c}"))
            for c in (0, 1)
        ]
        assert len(medium.radios) == 4 and houses[0].key != houses[1].key
        assert medium.radio_at(1, 1) is houses[1] and medium.radio_at(0, 1) is houses[0]
        for c, house in enumerate(houses):
            house.on_frame = lambda frame, event, c=c: got.append((c, frame.seq))
        houses[1].listen_always()  # houses[0] is deaf
        medium.observers.append(events.append)
        senders[1].data_request(1, b"\x01\x02")
        await asyncio.sleep(0.1)
        senders[0].data_request(1, b"\x01\x02")
        await asyncio.sleep(0.1)
        return houses, senders

    houses, senders = clock.run(main())
    assert got == [(1, senders[1].dsn)]
    lost = [e for e in events if e.outcome == "rx-off"]
    assert len(lost) == 1 and lost[0].receiver is houses[0]
