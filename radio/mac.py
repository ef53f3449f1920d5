"""IEEE 802.15.4 MAC frames (MPDU): frame versions 2003, 2006 (0, 1) and 2015 (2).

MPDU = MHR (frame control, sequence number, addressing fields, auxiliary security header) +
MAC payload + MIC + MFR (FCS). All multi-octet fields are little endian. Header and payload IEs
are not supported: such frames decode to ``BadFrame`` with a reason that says so.

A frame with the security enabled bit carries the auxiliary security header (2006 clause
7.6.2, 2015 clause 9.4): security control (security level, key identifier mode), frame counter
and key identifier. This module only reads and writes it and cuts the MIC off the end; the
CCM* transformation that makes and checks the MIC is ``radio.security``'s. A decoded secured
frame's ``payload`` is therefore the MAC payload as it went on the air (encrypted under the
ENC levels). 802.15.4-2003 frames (version 0) secured the 2003 way are not supported.

Which PAN identifiers are present follows the frame version:

- 2003/2006: the destination PAN ID is present with a destination address, the source PAN ID
  with a source address unless PAN ID compression is set and both addresses are present.
- 2015: table 7-2 of IEEE 802.15.4-2015 (``_pans_2015``), a function of both addressing
  modes and the PAN ID compression bit.

``data_frame`` / ``parse_data_header`` are the hot path: a 2006 data frame with short
addresses and PAN ID compression (acknowledgement requested or not), built and parsed with one
``struct`` call; ``secured_data_header`` and ``received_data_header`` are their twins for the
same frame secured. ``ack_frame`` builds the acknowledgement a CSMA-CA MAC answers with.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from radio.errors import BadFcs, BadFrame, Truncated
from radio.fcs import append_fcs, fcs16, fcs32


class FrameType(IntEnum):
    BEACON = 0
    DATA = 1
    ACK = 2
    COMMAND = 3


class AddrMode(IntEnum):
    NONE = 0
    SHORT = 2
    EXTENDED = 3


class SecurityLevel(IntEnum):
    """The security levels of 2006 table 95 / 2015 table 9-6: bit 2 encrypts, bits 0-1 give
    the MIC length (none, 4, 8 or 16 octets)."""

    NONE = 0
    MIC_32 = 1
    MIC_64 = 2
    MIC_128 = 3
    ENC = 4
    ENC_MIC_32 = 5
    ENC_MIC_64 = 6
    ENC_MIC_128 = 7

    @property
    def mic_octets(self) -> int:
        return (0, 4, 8, 16)[self & 3]

    @property
    def encrypted(self) -> bool:
        return bool(self & 4)

    def at_least(self, other: SecurityLevel) -> bool:
        """At least as secure as ``other`` (2006 7.6.2.2.1): it encrypts if ``other`` does,
        and its MIC is no shorter."""
        return self.encrypted >= other.encrypted and self.mic_octets >= other.mic_octets


class KeyIdMode(IntEnum):
    """Key identifier modes (2006 table 96): how the key is found. 0: implicitly, from the
    originator and recipient; 1: a key index with the default key source; 2 and 3: a key
    index with a 4- or 8-octet key source."""

    IMPLICIT = 0
    INDEX = 1
    SOURCE_4 = 2
    SOURCE_8 = 3

    @property
    def key_id_octets(self) -> int:
        return (0, 1, 5, 9)[self]


class AuxSecurityHeader(NamedTuple):
    """The auxiliary security header: security control, frame counter, key identifier (a
    tuple: one is made for every secured frame received)."""

    level: SecurityLevel
    frame_counter: int
    key_id_mode: KeyIdMode = KeyIdMode.IMPLICIT
    key_source: bytes | None = None  # modes 2 and 3: 4 or 8 octets, as on the air
    key_index: int | None = None  # modes 1 to 3

    @property
    def octets(self) -> int:
        return 5 + _KEY_ID_OCTETS[self.key_id_mode]

    def encode(self) -> bytes:
        mode = KeyIdMode(self.key_id_mode)
        level = SecurityLevel(self.level)
        if not 0 <= self.frame_counter <= 0xFFFFFFFF:
            raise ValueError(f"frame_counter={self.frame_counter!r} out of range 0..0xffffffff")
        source_octets = mode.key_id_octets - 1 if mode else 0
        if mode == KeyIdMode.IMPLICIT:
            if self.key_index is not None or self.key_source is not None:
                raise ValueError("key identifier mode 0 carries no key index nor key source")
        elif self.key_index is None or not 0 <= self.key_index <= 0xFF:
            raise ValueError(f"key identifier mode {int(mode)} needs key_index in 0..255")
        if source_octets and (self.key_source is None or len(self.key_source) != source_octets):
            raise ValueError(
                f"key identifier mode {int(mode)} needs a {source_octets}-octet key_source"
            )
        if mode == KeyIdMode.INDEX and self.key_source is not None:
            raise ValueError("key identifier mode 1 uses the default key source: no key_source")
        out = bytearray((level | mode << 3,))
        out += self.frame_counter.to_bytes(4, "little")
        if self.key_source is not None:
            out += self.key_source
        if self.key_index is not None:
            out.append(self.key_index)
        return bytes(out)


def decode_aux_security_header(data: bytes, pos: int, version: int) -> AuxSecurityHeader:
    """The auxiliary security header at ``data[pos:]`` of a frame of ``version``."""
    if pos >= len(data):
        raise Truncated("MHR ends before the auxiliary security header")
    control = data[pos]
    if version == 2 and control & 0x60:
        raise BadFrame("frame counter suppression and ASN in nonce (TSCH) are not supported")
    mode = _KEY_ID_MODES[control >> 3 & 3]
    end = pos + 5 + _KEY_ID_OCTETS[mode]
    if end > len(data):
        raise Truncated(f"auxiliary security header ends at octet {len(data)}, needs {end}")
    counter = int.from_bytes(data[pos + 1 : pos + 5], "little")
    source = bytes(data[pos + 5 : end - 1]) if mode >= KeyIdMode.SOURCE_4 else None
    index = data[end - 1] if mode else None
    return AuxSecurityHeader(_LEVELS[control & 7], counter, mode, source, index)


# The enums by value, for the receive path (calling an enum class costs a microsecond).
_LEVELS = tuple(SecurityLevel)
_KEY_ID_MODES = tuple(KeyIdMode)
_KEY_ID_OCTETS = tuple(mode.key_id_octets for mode in KeyIdMode)
_MIC_OCTETS = tuple(level.mic_octets for level in SecurityLevel)


# Frame control subfields (bit positions of IEEE 802.15.4-2015 figure 7-2).
_FT_MASK = 0x0007
_SECURITY = 1 << 3
_FRAME_PENDING = 1 << 4
_AR = 1 << 5
_PAN_ID_COMPRESSION = 1 << 6
_SEQ_SUPPRESSION = 1 << 8  # 2015 only
_IE_PRESENT = 1 << 9  # 2015 only
_DST_MODE_SHIFT = 10
_VERSION_SHIFT = 12
_SRC_MODE_SHIFT = 14

_ADDR_OCTETS = {AddrMode.NONE: 0, AddrMode.SHORT: 2, AddrMode.EXTENDED: 8}
_ADDR_MAX = {AddrMode.NONE: -1, AddrMode.SHORT: 0xFFFF, AddrMode.EXTENDED: 2**64 - 1}


@dataclass(frozen=True, slots=True)
class MacFrame:
    """One MAC frame. Absent fields are ``None``; ``payload`` excludes the command ID."""

    frame_type: FrameType
    seq: int | None  # None when suppressed (2015)
    dst_pan: int | None
    dst_addr: int | None  # short as int 0..0xFFFF, extended as int 0..2**64-1
    dst_mode: AddrMode
    src_pan: int | None
    src_addr: int | None
    src_mode: AddrMode
    payload: bytes = b""
    frame_version: int = 1
    ack_request: bool = False
    frame_pending: bool = False
    pan_id_compression: bool = False
    command_id: int | None = None  # COMMAND frames: the first payload octet
    security: AuxSecurityHeader | None = None  # the security enabled bit, and its header
    mic: bytes = b""  # secured frames: the MIC after the payload


def _pans_2006(dst: AddrMode, src: AddrMode, compression: bool) -> tuple[bool, bool]:
    both = dst != AddrMode.NONE and src != AddrMode.NONE
    return dst != AddrMode.NONE, src != AddrMode.NONE and not (compression and both)


def _pans_2015(dst: AddrMode, src: AddrMode, compression: bool) -> tuple[bool, bool]:
    """(destination PAN ID present, source PAN ID present): IEEE 802.15.4-2015 table 7-2."""
    none = AddrMode.NONE
    if dst == none and src == none:
        return compression, False
    if src == none:
        return not compression, False
    if dst == none:
        return False, not compression
    if dst == AddrMode.EXTENDED and src == AddrMode.EXTENDED:
        return not compression, False
    return True, not compression


def pans_present(
    version: int, dst: AddrMode, src: AddrMode, compression: bool
) -> tuple[bool, bool]:
    """Which PAN ID fields a frame of this version and addressing carries."""
    rule = _pans_2015 if version == 2 else _pans_2006
    return rule(dst, src, compression)


def _check_field(name: str, value: int | None, present: bool, maximum: int) -> None:
    if present and value is None:
        raise ValueError(f"{name} is required by this addressing mode / PAN ID compression")
    if not present and value is not None:
        raise ValueError(f"{name} must be None: the field is absent from this frame")
    if value is not None and not 0 <= value <= maximum:
        raise ValueError(f"{name}={value!r} out of range 0..{maximum:#x}")


def encode_mhr(frame: MacFrame) -> bytes:
    """The MAC header (frame control .. source address) of ``frame``."""
    version = frame.frame_version
    if version not in (0, 1, 2):
        raise ValueError(f"frame_version must be 0, 1 or 2, not {version!r}")
    ftype, dst, src = (
        FrameType(frame.frame_type),
        AddrMode(frame.dst_mode),
        AddrMode(frame.src_mode),
    )
    if frame.security is not None and version == 0:
        raise ValueError("frame security needs frame_version 1 or 2 (2003 security differs)")
    fc = (
        ftype
        | _SECURITY * (frame.security is not None)
        | _FRAME_PENDING * frame.frame_pending
        | _AR * frame.ack_request
        | _PAN_ID_COMPRESSION * frame.pan_id_compression
        | dst << _DST_MODE_SHIFT
        | version << _VERSION_SHIFT
        | src << _SRC_MODE_SHIFT
    )
    if frame.seq is None:
        if version != 2:
            raise ValueError("sequence number suppression needs frame_version 2")
        fc |= _SEQ_SUPPRESSION
    elif not 0 <= frame.seq <= 0xFF:
        raise ValueError(f"seq={frame.seq!r} out of range 0..255")
    dst_pan, src_pan = pans_present(version, dst, src, frame.pan_id_compression)
    _check_field("dst_pan", frame.dst_pan, dst_pan, 0xFFFF)
    _check_field("src_pan", frame.src_pan, src_pan, 0xFFFF)
    _check_field("dst_addr", frame.dst_addr, dst != AddrMode.NONE, _ADDR_MAX[dst])
    _check_field("src_addr", frame.src_addr, src != AddrMode.NONE, _ADDR_MAX[src])
    out = bytearray(fc.to_bytes(2, "little"))
    if frame.seq is not None:
        out.append(frame.seq)
    for value, octets in (
        (frame.dst_pan, 2),
        (frame.dst_addr, _ADDR_OCTETS[dst]),
        (frame.src_pan, 2),
        (frame.src_addr, _ADDR_OCTETS[src]),
    ):
        if value is not None:
            out += value.to_bytes(octets, "little")
    if frame.security is not None:
        out += frame.security.encode()
    return bytes(out)


def encode_mpdu(frame: MacFrame, fcs_octets: int = 4) -> bytes:
    """MHR + payload + MIC + FCS (2 or 4 octets). A secured frame's payload and MIC are
    written as given (``radio.security.secure_mpdu`` computes them)."""
    mic = b""
    if frame.security is not None:
        mic = frame.mic
        if len(mic) != SecurityLevel(frame.security.level).mic_octets:
            raise ValueError(
                f"a {SecurityLevel(frame.security.level).name} frame needs a "
                f"{SecurityLevel(frame.security.level).mic_octets}-octet MIC, not {len(mic)}"
            )
    elif frame.mic:
        raise ValueError("a MIC is only for secured frames")
    body = frame.payload
    if frame.frame_type == FrameType.COMMAND:
        if frame.command_id is None or not 0 <= frame.command_id <= 0xFF:
            raise ValueError("a COMMAND frame needs command_id in 0..255")
        body = bytes((frame.command_id,)) + body
    elif frame.command_id is not None:
        raise ValueError("command_id is only for COMMAND frames")
    return append_fcs(encode_mhr(frame) + body + mic, fcs_octets)


def _strip_fcs(mpdu: bytes, fcs_octets: int) -> bytes:
    if fcs_octets not in (2, 4):
        raise ValueError(f"fcs_octets must be 2 or 4, not {fcs_octets!r}")
    if len(mpdu) < 2 + fcs_octets:
        raise Truncated(f"MPDU of {len(mpdu)} octets is shorter than frame control + FCS")
    body = mpdu[:-fcs_octets]
    fcs = int.from_bytes(mpdu[-fcs_octets:], "little")
    expected = fcs32(body) if fcs_octets == 4 else fcs16(body)
    if fcs != expected:
        raise BadFcs(f"FCS-{8 * fcs_octets} {fcs:#x} != computed {expected:#x}")
    return body


def decode_mpdu(mpdu: bytes, fcs_octets: int = 4) -> MacFrame:
    """Check the FCS and parse the MHR; raises ``BadFcs``, ``BadFrame`` or ``Truncated``."""
    return decode_body(_strip_fcs(bytes(mpdu), fcs_octets))[0]


def decode_body(body: bytes) -> tuple[MacFrame, int]:
    """The frame in an MPDU without its FCS, and the length of its MHR (the auxiliary
    security header included)."""
    if len(body) < 2:
        raise Truncated(f"{len(body)} octets: no frame control")
    fc = int.from_bytes(body[:2], "little")
    version = (fc >> _VERSION_SHIFT) & 3
    if version == 3:
        raise BadFrame("frame version 3 is reserved")
    ftype = fc & _FT_MASK
    if ftype > FrameType.COMMAND:
        raise BadFrame(f"frame type {ftype} not supported (beacon/data/ack/command only)")
    if fc & _SECURITY and version == 0:
        raise BadFrame("802.15.4-2003 frame security is not supported")
    if version == 2 and fc & _IE_PRESENT:
        raise BadFrame("information elements are not supported")
    try:
        dst = AddrMode((fc >> _DST_MODE_SHIFT) & 3)
        src = AddrMode((fc >> _SRC_MODE_SHIFT) & 3)
    except ValueError:
        raise BadFrame("addressing mode 1 is reserved") from None
    compression = bool(fc & _PAN_ID_COMPRESSION)
    pos = 2
    seq = None
    if not (version == 2 and fc & _SEQ_SUPPRESSION):
        if len(body) < 3:
            raise Truncated("MHR ends before the sequence number")
        seq = body[2]
        pos = 3
    dst_pan_here, src_pan_here = pans_present(version, dst, src, compression)
    fields: list[int | None] = []
    for present, octets in (
        (dst_pan_here, 2),
        (dst != AddrMode.NONE, _ADDR_OCTETS[dst]),
        (src_pan_here, 2),
        (src != AddrMode.NONE, _ADDR_OCTETS[src]),
    ):
        if not present:
            fields.append(None)
            continue
        if pos + octets > len(body):
            raise Truncated(f"MHR ends at octet {len(body)}, addressing needs {pos + octets}")
        fields.append(int.from_bytes(body[pos : pos + octets], "little"))
        pos += octets
    security = None
    if fc & _SECURITY:
        security = decode_aux_security_header(body, pos, version)
        pos += security.octets
    header = pos
    mic_octets = security.level.mic_octets if security is not None else 0
    if len(body) - pos < mic_octets:
        raise Truncated(f"{len(body) - pos} octets after the MHR, the MIC alone needs {mic_octets}")
    payload = body[pos : len(body) - mic_octets]
    mic = body[len(body) - mic_octets :]
    command_id = None
    if ftype == FrameType.COMMAND:
        if not payload:
            raise BadFrame("command frame without a command identifier")
        command_id, payload = payload[0], payload[1:]
    frame = MacFrame(
        frame_type=FrameType(ftype),
        seq=seq,
        dst_pan=fields[0],
        dst_addr=fields[1],
        dst_mode=dst,
        src_pan=fields[2],
        src_addr=fields[3],
        src_mode=src,
        payload=payload,
        frame_version=version,
        ack_request=bool(fc & _AR),
        frame_pending=bool(fc & _FRAME_PENDING),
        pan_id_compression=compression,
        command_id=command_id,
        security=security,
        mic=mic,
    )
    return frame, header


# The hot-path layout: data, PAN ID compression, short addresses, frame version 1 (2006).
_DATA_FC = (
    FrameType.DATA
    | _PAN_ID_COMPRESSION
    | AddrMode.SHORT << _DST_MODE_SHIFT
    | 1 << _VERSION_SHIFT
    | AddrMode.SHORT << _SRC_MODE_SHIFT
)
_DATA_FC_AR = _DATA_FC | _AR
_SECURED_DATA_FC = _DATA_FC | _SECURITY
# What makes a frame an acknowledgement the general decoder reads as such: its type, no
# security, no addresses, version 0 or 1.
_ACK_MASK = _FT_MASK | _SECURITY | 3 << _DST_MODE_SHIFT | 3 << _VERSION_SHIFT | 3 << _SRC_MODE_SHIFT
_ACKS = (FrameType.ACK, FrameType.ACK | 1 << _VERSION_SHIFT)
_DATA_HEADER = struct.Struct("<HBHHH")  # frame control, seq, PAN ID, destination, source
DATA_HEADER_OCTETS = _DATA_HEADER.size


class DataHeader(NamedTuple):
    seq: int | None  # None: suppressed (2015 frames)
    pan: int | None  # None: no destination PAN ID
    dst: int
    src: int | None  # None: no source address
    payload: bytes
    ack_request: bool = False


def data_frame(
    src: int,
    dst: int,
    pan: int,
    seq: int,
    payload: bytes,
    fcs_octets: int = 4,
    ack_request: bool = False,
) -> bytes:
    """MPDU of a 2006 data frame, short addresses, PAN ID compression (9-octet MHR)."""
    fc = _DATA_FC_AR if ack_request else _DATA_FC
    body = _DATA_HEADER.pack(fc, seq, pan, dst, src) + payload
    if fcs_octets == 4:  # 9 octets or more: no padding for the FCS-32 (radio.fcs.fcs32)
        return body + zlib.crc32(body).to_bytes(4, "little")
    return append_fcs(body, fcs_octets)


def parse_data_header(mpdu: bytes, fcs_octets: int = 4, *, fcs_checked: bool = False) -> DataHeader:
    """Inverse of ``data_frame``: checks the FCS (unless the caller already did, as
    ``radio.sun_fsk.decode_ppdu`` does); ``BadFrame`` if the MHR has another layout."""
    body = mpdu[:-fcs_octets] if fcs_checked else _strip_fcs(mpdu, fcs_octets)
    if len(body) < DATA_HEADER_OCTETS:
        raise Truncated(f"{len(body)} octets, a short-address data MHR needs 9")
    fc, seq, pan, dst, src = _DATA_HEADER.unpack_from(body)
    if fc != _DATA_FC:
        if fc == _DATA_FC_AR:
            return DataHeader(seq, pan, dst, src, body[DATA_HEADER_OCTETS:], True)
        raise BadFrame(f"frame control {fc:#06x} is not a short-address compressed data frame")
    return DataHeader(seq, pan, dst, src, body[DATA_HEADER_OCTETS:])


def ack_frame(seq: int, fcs_octets: int = 2, frame_pending: bool = False) -> bytes:
    """MPDU of an acknowledgement (2006 version): frame control, sequence number, FCS."""
    fc = FrameType.ACK | _FRAME_PENDING * frame_pending | 1 << _VERSION_SHIFT
    return append_fcs(struct.pack("<HB", fc, seq), fcs_octets)


# ... secured: the same with the auxiliary security header, key identifier mode 0 or 1.
_SECURED_HEADERS = (struct.Struct("<HBHHHBI"), struct.Struct("<HBHHHBIB"))


def secured_data_header(
    src: int, dst: int, pan: int, seq: int, control: int, counter: int, key_index: int | None
) -> bytes:
    """The MHR of ``data_frame``'s layout with the security enabled bit and the auxiliary
    security header (security ``control``, frame ``counter``, and in key identifier mode 1 the
    ``key_index``): the fast twin of ``encode_mhr``."""
    if key_index is None:
        return _SECURED_HEADERS[0].pack(_SECURED_DATA_FC, seq, pan, dst, src, control, counter)
    return _SECURED_HEADERS[1].pack(
        _SECURED_DATA_FC, seq, pan, dst, src, control, counter, key_index
    )


class SecuredDataHeader(NamedTuple):
    """A received secured data frame before the CCM* inverse (``radio.security``):
    ``header`` is its MHR with the auxiliary security header, the open part of the CCM*
    input; ``payload`` the MAC payload as on the air; ``mic`` its MIC."""

    seq: int | None
    pan: int | None
    dst: int
    src: int | None
    payload: bytes
    aux: AuxSecurityHeader
    header: bytes
    mic: bytes
    src_extended: bool = False  # src is an extended address (else a short one)


def received_data_header(mpdu: bytes, fcs_octets: int = 4) -> DataHeader | SecuredDataHeader | None:
    """The data-frame header of a received MPDU whose FCS the PHY has checked: the fast parse
    of our own data frames (`parse_data_header`'s layout, plain or secured), else the general
    decoder; None for a frame that is not a data frame to a short or extended address."""
    body = mpdu[:-fcs_octets]
    if len(body) >= DATA_HEADER_OCTETS:
        fc, seq, pan, dst, src = _DATA_HEADER.unpack_from(body)
        if fc == _DATA_FC:
            return DataHeader(seq, pan, dst, src, body[DATA_HEADER_OCTETS:])
        if fc == _DATA_FC_AR:
            return DataHeader(seq, pan, dst, src, body[DATA_HEADER_OCTETS:], True)
        if fc == _SECURED_DATA_FC:
            return _secured_short(body, seq, pan, dst, src)
    if len(body) == 3 and int.from_bytes(body[:2], "little") & _ACK_MASK in _ACKS:
        return None  # an acknowledgement (2003/2006, no addresses, no security)
    return _general_header(body)


def _secured_short(body: bytes, seq: int, pan: int, dst: int, src: int) -> SecuredDataHeader:
    """The rest of a secured data frame of the hot-path layout (``data_frame``'s)."""
    control = body[DATA_HEADER_OCTETS]
    mode = control >> 3 & 3
    header = DATA_HEADER_OCTETS + 5 + mode
    if mode <= KeyIdMode.INDEX and len(body) >= header:  # our own key identifier modes
        counter = int.from_bytes(body[DATA_HEADER_OCTETS + 1 : DATA_HEADER_OCTETS + 5], "little")
        index = body[header - 1] if mode else None
        aux = AuxSecurityHeader(_LEVELS[control & 7], counter, _KEY_ID_MODES[mode], None, index)
    else:
        aux = decode_aux_security_header(body, DATA_HEADER_OCTETS, 1)
        header = DATA_HEADER_OCTETS + aux.octets
    mic_octets = _MIC_OCTETS[control & 7]
    if len(body) - header < mic_octets:
        raise Truncated(
            f"{len(body) - header} octets after the MHR, the MIC alone needs {mic_octets}"
        )
    end = len(body) - mic_octets
    return SecuredDataHeader(seq, pan, dst, src, body[header:end], aux, body[:header], body[end:])


def _general_header(body: bytes) -> DataHeader | SecuredDataHeader | None:
    mac, header = decode_body(body)
    if mac.frame_type != FrameType.DATA or mac.dst_addr is None:
        return None
    if mac.security is None:
        return DataHeader(
            mac.seq, mac.dst_pan, mac.dst_addr, mac.src_addr, mac.payload, mac.ack_request
        )
    return SecuredDataHeader(
        mac.seq,
        mac.dst_pan,
        mac.dst_addr,
        mac.src_addr,
        mac.payload,
        mac.security,
        body[:header],
        mac.mic,
        mac.src_mode == AddrMode.EXTENDED,
    )
