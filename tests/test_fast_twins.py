"""Every fast twin of a checked path agrees with it: the hot path's shortcuts (bit flips
without checks, the data-header fast parse, meter reports from cached load words, cached load
decoding) give exactly what the general code gives."""

from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from devices.appliance import ApplianceSpec, Priority
from devices.home_gateway import GatewaySlots, HomeGateway
from devices.house import House
from devices.messages import LoadState, MeterReport, decode_payload, reported_loads
from radio.errors import DecodeError
from radio.fcs import append_fcs
from radio.mac import (
    AddrMode,
    AuxSecurityHeader,
    FrameType,
    KeyIdMode,
    MacFrame,
    SecurityLevel,
    data_frame,
    decode_body,
    decode_mpdu,
    encode_mpdu,
    received_data_header,
)
from radio.security import MacSecurity, secure_mpdu
from radio.sun_fsk import flip_bits, flip_error_bits
from radio.tdma import Superframe

TWINS = settings(max_examples=400, deadline=None)


@TWINS
@given(st.binary(min_size=1, max_size=120), st.data())
def test_error_bit_flips_are_flip_bits(bits, data):
    n = 8 * len(bits)
    positions = data.draw(st.sets(st.integers(0, n - 1), max_size=min(n, 60)))
    # in the order an error model may give them: any order, each once
    pos = np.array(data.draw(st.permutations(sorted(positions))), dtype=np.int64)
    assert flip_error_bits(bits, pos) == flip_bits(bits, pos)


def _general_header(mpdu: bytes, fcs_octets: int):
    mac = decode_mpdu(mpdu, fcs_octets)
    if mac.frame_type != FrameType.DATA or mac.dst_addr is None:
        return None
    plain = (mac.seq, mac.dst_pan, mac.dst_addr, mac.src_addr, mac.payload)
    if mac.security is None:
        return (*plain, mac.ack_request)
    _, header = decode_body(mpdu[:-fcs_octets])
    secured = (mac.security, mpdu[:header], mac.mic, mac.src_mode == AddrMode.EXTENDED)
    return plain + secured


ADDRESS = st.sampled_from([AddrMode.SHORT, AddrMode.EXTENDED])


@st.composite
def mpdus(draw):
    """Our own data frames, other MAC layouts, and random octets with a good FCS."""
    fcs = draw(st.sampled_from([2, 4]))
    kind = draw(st.sampled_from(["ours", "secured", "other", "random", "ack"]))
    payload = draw(st.binary(max_size=30))
    if kind == "ours":
        src, dst, pan = (draw(st.integers(0, 0xFFFF)) for _ in range(3))
        seq = draw(st.integers(0, 255))
        return data_frame(src, dst, pan, seq, payload, fcs, draw(st.booleans())), fcs
    if kind == "ack":  # frame type 2 with any other bits: the acknowledgement's fast path
        fc = 0x0002 | draw(st.integers(0, 0xFFFF)) & ~0x0007
        head = fc.to_bytes(2, "little") + bytes([draw(st.integers(0, 255))])
        return append_fcs(head + draw(st.binary(max_size=2)), fcs), fcs
    if kind == "secured":  # ours secured, by the fast twin or the general codec
        src, dst, pan = (draw(st.integers(0, 0xFFFF)) for _ in range(3))
        seq = draw(st.integers(0, 255))
        level = draw(st.sampled_from(list(SecurityLevel)[1:]))
        mode = draw(st.sampled_from([KeyIdMode.IMPLICIT, KeyIdMode.INDEX]))
        security = MacSecurity(7, level, {3: bytes(16)}, key_id_mode=mode, key_index=3)
        return security.secure_data(src, dst, pan, seq, payload, fcs), fcs
    if kind == "other":
        dst_mode, src_mode = draw(ADDRESS), draw(ADDRESS)
        wide = {AddrMode.SHORT: 0xFFFF, AddrMode.EXTENDED: 2**64 - 1}
        frame = MacFrame(
            frame_type=draw(st.sampled_from([FrameType.DATA, FrameType.DATA, FrameType.BEACON])),
            frame_version=draw(st.sampled_from([0, 1])),
            seq=draw(st.integers(0, 255)),
            dst_pan=draw(st.integers(0, 0xFFFF)),
            dst_addr=draw(st.integers(0, wide[dst_mode])),
            dst_mode=dst_mode,
            src_pan=draw(st.integers(0, 0xFFFF)),
            src_addr=draw(st.integers(0, wide[src_mode])),
            src_mode=src_mode,
            pan_id_compression=draw(st.booleans()),
            ack_request=draw(st.booleans()),
            payload=payload,
        )
        if frame.frame_version == 1 and draw(st.booleans()):
            level = draw(st.sampled_from(list(SecurityLevel)))
            aux = AuxSecurityHeader(level, draw(st.integers(0, 2**32 - 2)))
            try:
                return secure_mpdu(replace(frame, security=aux), bytes(16), 5, fcs), fcs
            except (ValueError, DecodeError):
                pass
        try:
            return encode_mpdu(frame, fcs), fcs
        except ValueError:
            return data_frame(1, 2, 3, 4, payload, fcs), fcs
    return append_fcs(draw(st.binary(min_size=0, max_size=40)), fcs), fcs


@TWINS
@example((b"\x00" * 5, 2))  # a 3-octet beacon MHR with a good FCS-16: not a data frame
@given(mpdus())
def test_the_received_data_header_is_what_the_general_decoder_reads(case):
    mpdu, fcs = case
    try:
        general = _general_header(mpdu, fcs)
    except DecodeError:
        general = DecodeError
    try:
        fast = received_data_header(mpdu, fcs)
        fast = None if fast is None else tuple(fast)
    except DecodeError:
        fast = DecodeError
    assert fast == general


SPECS = [
    ApplianceSpec("ac", 831.0, Priority.HIGH, 1800.0, 317.6),
    ApplianceSpec("tv", 141.0, Priority.LOW, 1800.0, 771.4),
    ApplianceSpec("lamp", 60.0, Priority.LOW, 1200.0, 800.0, units=5),
]


class _Radio:
    """Just enough of a radio for a gateway that is never run."""

    on_frame = None


@TWINS
@given(st.integers(0, 2**32 - 1), st.integers(0, 63), st.integers(0, 255), st.integers(0, 4999))
def test_a_gateways_report_payload_is_its_report_encoded(seed, held, seq, index):
    house = House(index, SPECS, np.random.default_rng(seed))
    for i, load in enumerate(house.curtailable):
        house.set_held(load, bool(held >> i & 1))
    slots = GatewaySlots(Superframe(0.0, 0.0192, 4), 0, 2, 0xF000)
    gateway = HomeGateway(
        "house", index + 1, (0.0, 0.0), None, house=house, radio=_Radio(), slots=slots
    )
    gateway.seq = seq
    assert gateway.report_payload() == gateway.report().encode()
    assert decode_payload(gateway.report_payload()) == gateway.report()


LOADS = st.lists(
    st.builds(LoadState, st.integers(0, 0x7FFF), st.booleans(), st.booleans()), max_size=8
)


def _by_the_book(report: MeterReport) -> bytes:
    """docs/messages.md, octet by octet: header (version 1, type 1), house u16, seq u8,
    consumed u16, held mask u8, then a load word u16 per load (bit 15: demanded)."""
    held = sum(1 << i for i, load in enumerate(report.loads) if load.held)
    out = bytes([0x11]) + struct.pack("<HBHB", report.house, report.seq, report.consumed_w, held)
    for load in report.loads:
        out += struct.pack("<H", load.power_w | (0x8000 if load.demanded else 0))
    return out


@TWINS
@given(st.integers(0, 0xFFFF), st.integers(0, 255), st.integers(0, 0xFFFF), LOADS)
def test_meter_reports_from_cached_words_and_cached_decoding_are_the_format(house, seq, w, loads):
    report = MeterReport(house, seq, w, tuple(loads))
    assert report.encode() == _by_the_book(report)
    assert MeterReport.decode(report.encode()) == report
    powers = tuple(load.power_w for load in loads)
    demanded = sum(1 << i for i, load in enumerate(loads) if load.demanded)
    held = sum(1 << i for i, load in enumerate(loads) if load.held)
    assert reported_loads(powers, demanded, held)[0] == tuple(loads)
