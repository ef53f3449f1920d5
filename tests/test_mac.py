"""MAC frame codec: round trips, the PAN ID rules of 2006 and 2015, scapy cross-check."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scapy.layers.dot15d4 import Dot15d4Data, Dot15d4FCS

from radio.errors import BadFcs, BadFrame, Truncated
from radio.fcs import append_fcs
from radio.mac import (
    AddrMode,
    FrameType,
    MacFrame,
    data_frame,
    decode_mpdu,
    encode_mpdu,
    pans_present,
    parse_data_header,
)

N, S, E = AddrMode.NONE, AddrMode.SHORT, AddrMode.EXTENDED

# IEEE 802.15.4-2015 table 7-2: dst mode, src mode, compression -> dst PAN, src PAN present
TABLE_7_2 = [
    (N, N, 0, False, False),
    (N, N, 1, True, False),
    (S, N, 0, True, False),
    (E, N, 0, True, False),
    (S, N, 1, False, False),
    (E, N, 1, False, False),
    (N, S, 0, False, True),
    (N, E, 0, False, True),
    (N, S, 1, False, False),
    (N, E, 1, False, False),
    (E, E, 0, True, False),
    (E, E, 1, False, False),
    (S, S, 0, True, True),
    (S, E, 0, True, True),
    (E, S, 0, True, True),
    (S, E, 1, True, False),
    (E, S, 1, True, False),
    (S, S, 1, True, False),
]


@pytest.mark.parametrize(("dst", "src", "comp", "dst_pan", "src_pan"), TABLE_7_2)
def test_2015_pan_id_table(dst, src, comp, dst_pan, src_pan):
    assert pans_present(2, dst, src, bool(comp)) == (dst_pan, src_pan)


@pytest.mark.parametrize("version", [0, 1])
def test_2006_pan_id_rules(version):
    # 2006 7.2.1.1.5: compression drops the source PAN ID only when both addresses are there
    assert pans_present(version, S, S, True) == (True, False)
    assert pans_present(version, S, E, False) == (True, True)
    assert pans_present(version, N, S, True) == (False, True)
    assert pans_present(version, E, N, True) == (True, False)
    assert pans_present(version, N, N, False) == (False, False)


@st.composite
def frames(draw):
    version = draw(st.sampled_from([0, 1, 2]))
    ftype = draw(st.sampled_from(list(FrameType)))
    dst, src = draw(st.sampled_from(list(AddrMode))), draw(st.sampled_from(list(AddrMode)))
    comp = draw(st.booleans())
    dst_pan, src_pan = pans_present(version, dst, src, comp)

    def addr(mode):
        return None if mode == N else draw(st.integers(0, 0xFFFF if mode == S else 2**64 - 1))

    return MacFrame(
        frame_type=ftype,
        seq=draw(st.integers(0, 255) | st.none()) if version == 2 else draw(st.integers(0, 255)),
        dst_pan=draw(st.integers(0, 0xFFFF)) if dst_pan else None,
        dst_addr=addr(dst),
        dst_mode=dst,
        src_pan=draw(st.integers(0, 0xFFFF)) if src_pan else None,
        src_addr=addr(src),
        src_mode=src,
        payload=draw(st.binary(max_size=20)),
        frame_version=version,
        ack_request=draw(st.booleans()),
        frame_pending=draw(st.booleans()),
        pan_id_compression=comp,
        command_id=draw(st.integers(0, 255)) if ftype == FrameType.COMMAND else None,
    )


@settings(max_examples=300, deadline=None)
@given(frames(), st.sampled_from([2, 4]))
def test_round_trip(frame, fcs_octets):
    mpdu = encode_mpdu(frame, fcs_octets)
    assert decode_mpdu(mpdu, fcs_octets) == frame


def test_header_layout_by_hand():
    # data, AR, PAN ID compression, short -> short, 2006: FC 0x9861, seq, PAN, dst, src
    frame = MacFrame(FrameType.DATA, 7, 0xABCD, 0x1234, S, None, 0x0001, S, b"hi", 1, True,
                     pan_id_compression=True)  # fmt: skip
    assert encode_mpdu(frame, 2)[:-2] == bytes.fromhex("6198 07 cdab 3412 0100") + b"hi"
    # 2015 frame, sequence number suppressed, extended -> extended, compressed: no PAN IDs
    frame = MacFrame(FrameType.DATA, None, None, 2**64 - 2, E, None, 1, E, b"", 2,
                     pan_id_compression=True)  # fmt: skip
    assert encode_mpdu(frame, 2)[:-2] == bytes.fromhex("41ed") + (2**64 - 2).to_bytes(
        8, "little"
    ) + (1).to_bytes(8, "little")


def test_encode_rejects_inconsistent_frames():
    with pytest.raises(ValueError, match="src_pan must be None"):
        encode_mpdu(MacFrame(FrameType.DATA, 1, 1, 2, S, 1, 3, S, pan_id_compression=True))
    with pytest.raises(ValueError, match="suppression"):
        encode_mpdu(MacFrame(FrameType.DATA, None, 1, 2, S, None, 3, S, pan_id_compression=True))
    with pytest.raises(ValueError, match="command_id"):
        encode_mpdu(MacFrame(FrameType.COMMAND, 1, 1, 2, S, 1, 3, S))


def test_data_frame_fast_path_agrees_with_general_codec():
    mpdu = data_frame(src=0x0102, dst=0xFFFF, pan=0xBEEF, seq=200, payload=b"\x01\x02\x03")
    frame = decode_mpdu(mpdu)
    assert frame == MacFrame(FrameType.DATA, 200, 0xBEEF, 0xFFFF, S, None, 0x0102, S,
                             b"\x01\x02\x03", 1, pan_id_compression=True)  # fmt: skip
    assert encode_mpdu(frame) == mpdu
    assert parse_data_header(mpdu) == (200, 0xBEEF, 0xFFFF, 0x0102, b"\x01\x02\x03", False)
    assert parse_data_header(data_frame(1, 2, 3, 4, b"", 2), 2).payload == b""
    with pytest.raises(BadFrame):
        parse_data_header(encode_mpdu(MacFrame(FrameType.DATA, 1, 1, 2, S, 1, 3, S)))


def test_decode_errors():
    good = data_frame(1, 2, 3, 4, b"x")
    with pytest.raises(BadFcs):
        decode_mpdu(good[:-1] + bytes([good[-1] ^ 0x80]))
    with pytest.raises(Truncated):
        decode_mpdu(b"\x01\x02")
    with pytest.raises(Truncated):  # FCS fine, addressing cut short
        decode_mpdu(append_fcs(good[:5]))
    for fc, reason in [
        (0x3041, "reserved"),  # frame version 3
        (0x8849, "2003 frame security"),  # security enabled in a frame of version 0
        (0xA241, "information elements"),
        (0x9441, "addressing mode 1"),
        (0x9845, "frame type 5"),
    ]:
        with pytest.raises(BadFrame, match=reason):
            decode_mpdu(append_fcs(fc.to_bytes(2, "little") + good[2:-4]))
    with pytest.raises(BadFrame, match="command identifier"):
        decode_mpdu(append_fcs(bytes.fromhex("4398 01 0300 0200 0100")))


@settings(max_examples=100, deadline=None)
@given(
    st.integers(0, 255),
    st.integers(0, 0xFFFF),
    st.sampled_from([(S, 0, 0xFFFF), (E, 0, 2**64 - 1)]),
    st.sampled_from([(S, 0, 0xFFFF), (E, 0, 2**64 - 1)]),
    st.booleans(),
    st.data(),
)
def test_scapy_cross_check(seq, pan, dst_m, src_m, comp, data):
    """Our bytes dissect to the same fields in scapy, and scapy's bytes decode with ours."""
    dst_addr = data.draw(st.integers(dst_m[1], dst_m[2]))
    src_addr = data.draw(st.integers(src_m[1], src_m[2]))
    src_pan = None if comp else data.draw(st.integers(0, 0xFFFF))
    payload = data.draw(st.binary(max_size=8))
    frame = MacFrame(FrameType.DATA, seq, pan, dst_addr, dst_m[0], src_pan, src_addr, src_m[0],
                     payload, 1, pan_id_compression=comp)  # fmt: skip
    ours = encode_mpdu(frame, 2)
    pkt = Dot15d4FCS(ours)
    assert pkt.fcf_frametype == 1 and pkt.seqnum == seq and pkt.fcf_framever == 1
    assert pkt.fcf_panidcompress == comp
    assert pkt.fcf_destaddrmode == dst_m[0] and pkt.fcf_srcaddrmode == src_m[0]
    d = pkt[Dot15d4Data]
    assert (d.dest_panid, d.dest_addr, d.src_addr) == (pan, dst_addr, src_addr)
    if not comp:
        assert d.src_panid == src_pan
    header = len(ours) - len(payload) - 2  # scapy dissects the payload as 6LoWPAN: skip it
    assert bytes(pkt)[:header] == ours[:header]
    built = Dot15d4FCS(fcf_frametype=1, fcf_framever=1, fcf_panidcompress=comp, seqnum=seq,
                       fcf_destaddrmode=int(dst_m[0]), fcf_srcaddrmode=int(src_m[0])) / Dot15d4Data(
        dest_panid=pan, dest_addr=dst_addr, src_addr=src_addr,
        **({} if comp else {"src_panid": src_pan}),
    ) / payload  # fmt: skip
    assert decode_mpdu(bytes(built), 2) == frame
