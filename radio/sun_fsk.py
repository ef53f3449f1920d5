"""The SUN FSK PPDU of IEEE 802.15.4-2020 section 19 (802.15.4g): bits on the air.

PPDU = SHR (preamble, SFD) + PHR + PSDU, each transmitted first bit first::

    preamble   0x55 x n (01010101...), n = 4..1000 octets
    SFD        16 bits, leftmost first; depends on phySunFskSfd and on FEC (coded/uncoded)
    PHR        b0 mode switch, b1-b2 reserved, b3 FCS type (1: FCS-16), b4 data whitening,
               b5-b15 frame length (PSDU octets incl. FCS, MSB first)
    PSDU       octets LSB first

With FEC (rate 1/2, K = 4, ``radio.fec``) PHR + PSDU + tail (3 bits) + pad (to a multiple
of 16 bits) are encoded, optionally interleaved in blocks of 16 code symbols, and whitened
from the first coded bit after the coded PHR on. Without FEC only the PSDU is whitened.
Whitening: PN9 (x^9 + x^5 + 1, seed 0x1FF, restarted per frame).

Bit strings are ``bytes`` in air order: the first bit on air is the MSB of byte 0. Every
PPDU of this PHY is a whole number of octets (preamble and SFD are, the uncoded PHR + PSDU
are, and the coded part is 32 bits per interleaver block).

Receiver (``decode_ppdu``): it looks for the first exact 16-bit SFD (coded or uncoded value of
the configured phySunFskSfd) at any bit offset, ignoring what precedes it: any preamble
length is accepted and preamble bit errors are harmless, while an SFD with a bit error is
missed (NoSfd). The SFD says whether FEC is on; which code (phyFskFecScheme) and whether
interleaving is on are PIB attributes the receiver must be given (``fec``, ``interleave``).
Pad bits are ignored, whatever their values. A coded frame is first checked exactly
(``ConvCode.decode_exact``): when the received word is a terminated codeword, it is the
maximum likelihood decision; otherwise the Viterbi decoder runs over PHR, PSDU and tail
(trellis ends in state 0).

Speed: the coded part of a frame is one Python int (16 symbols = 32 bits per interleaver
block) and every step works on all of it at once: the code as GF(2) polynomial arithmetic
(``radio.fec``), the interleaver as two delta swaps over all blocks, whitening as one XOR
with a cached mask (in symbol order, so that it commutes with the interleaver).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple
from zlib import crc32

import numpy as np

from radio.errors import BadFcs, BadPhr, FecFailure, NoSfd, Truncated
from radio.fcs import REVERSE, fcs_ok
from radio.fec import CODES, ConvCode

MAX_PSDU = 2047
PREAMBLE_OCTET = 0x55
SFD = {(0, False): 0x904E, (0, True): 0x6F4E, (1, False): 0x7A0E, (1, True): 0x632D}
# Interleaver, IEEE 802.15.4-2020 19.3.5: output symbol k = input symbol INTERLEAVER[k].
# The permutation is its own inverse.
INTERLEAVER = tuple(15 - 4 * (k % 4) - k // 4 for k in range(16))
TAIL_BITS = 3
# Pad bit values used by our encoder: those of the examples of IEEE 802.15.4g annex O
# (5 pad bits for an odd PSDU length, 13 for an even one). Receivers ignore them.
PAD = {5: 0b01011, 13: 0b0101100001011}
# their symbols: after the tail, the encoder is in state 0
_PAD_SYMBOLS = {
    name: {n: code.run(0, bits, n)[0] for n, bits in PAD.items()} for name, code in CODES.items()
}

FecScheme = Literal["none", "nrnsc", "rsc"]


def _pn9(n: int) -> int:
    state, bits = 0x1FF, 0
    for _ in range(n):
        b = (state ^ state >> 5) & 1
        state = state >> 1 | b << 8
        bits = bits << 1 | b
    return bits


# Longest whitened run: the coded PSDU of a 2047-octet frame (plus tail and pad).
_PN9_BITS = 2 * (8 * MAX_PSDU + 32)
_PN9 = _pn9(_PN9_BITS)
_pn9_cache: dict[int, int] = {}


def pn9(n: int) -> int:
    """First ``n`` bits of the PN9 whitening sequence, as an int (first bit = MSB)."""
    seq = _pn9_cache.get(n)
    if seq is None:
        seq = _pn9_cache[n] = _PN9 >> (_PN9_BITS - n)
    return seq


def phr_value(length: int, fcs_octets: int, whiten: bool) -> int:
    """The 16 PHR bits in air order (b0 = MSB)."""
    return (fcs_octets == 2) << 12 | whiten << 11 | length


@dataclass(frozen=True, slots=True)
class PhyConfig:
    fec: FecScheme = "nrnsc"
    interleave: bool = True  # only meaningful with FEC
    whiten: bool = True
    fcs_octets: int = 4  # goes in the PHR FCS type bit
    sfd: int = 0  # phySunFskSfd
    preamble_octets: int = 4
    # derived once, for the encoder: SHR octets, PHR bits less the length
    _shr: bytes = field(init=False, repr=False, compare=False)
    _phr: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.fec not in ("none", "nrnsc", "rsc"):
            raise ValueError(f"fec must be 'none', 'nrnsc' or 'rsc', not {self.fec!r}")
        if self.fcs_octets not in (2, 4):
            raise ValueError(f"fcs_octets must be 2 or 4, not {self.fcs_octets!r}")
        if self.sfd not in (0, 1):
            raise ValueError(f"sfd (phySunFskSfd) must be 0 or 1, not {self.sfd!r}")
        if not 4 <= self.preamble_octets <= 1000:
            raise ValueError(f"preamble_octets must be 4..1000, not {self.preamble_octets!r}")
        sfd = SFD[self.sfd, self.fec != "none"].to_bytes(2, "big")
        object.__setattr__(self, "_shr", bytes([PREAMBLE_OCTET]) * self.preamble_octets + sfd)
        object.__setattr__(self, "_phr", phr_value(0, self.fcs_octets, self.whiten))


class Reception(NamedTuple):
    psdu: bytes  # the PSDU as received, FCS included (the MPDU)
    fcs_octets: int
    whitened: bool
    coded: bool
    corrected_bits: int  # coded bits the Viterbi decoder flipped (0 when uncoded)


class Phr(NamedTuple):
    mode_switch: bool
    fcs_octets: int
    whitened: bool
    length: int

    @classmethod
    def parse(cls, value: int) -> Phr:
        phr = cls(
            mode_switch=bool(value >> 15),
            fcs_octets=2 if value >> 12 & 1 else 4,
            whitened=bool(value >> 11 & 1),
            length=value & 0x7FF,
        )
        if phr.mode_switch:
            raise BadPhr("mode switch PHR: not supported")
        if phr.length < phr.fcs_octets:
            raise BadPhr(
                f"frame length {phr.length} is shorter than its {phr.fcs_octets}-octet FCS"
            )
        return phr


# -- the coded part as one int --------------------------------------------------------------
# Coded frames are handled as ints of 16 symbols (32 bits) per interleaver block; the code
# works on symbols in time order (radio.fec), the interleaver permutes each block.


def _coded_layout(length: int) -> tuple[int, int]:
    """(interleaver blocks, pad bits) of a coded frame with a ``length``-octet PSDU."""
    n = 16 + 8 * length + TAIL_BITS
    blocks = -(-n // 16)
    return blocks, 16 * blocks - n


_LAYOUT = [_coded_layout(length) for length in range(MAX_PSDU + 1)]
_MAX_CODED = 4 * _LAYOUT[MAX_PSDU][0]  # octets
_lane_masks: dict[int, tuple[int, int]] = {}


def _interleave(symbols: int, nbytes: int) -> int:
    """The interleaver on each 32-bit block of ``symbols`` (``nbytes`` octets); an involution.

    Symbol k = 4q + r of a block takes symbol 4(3 - r) + (3 - q): the 4 x 4 symbol matrix
    flipped about its anti-diagonal. That is two delta swaps on every block at once: the
    top-left and bottom-right 2 x 2 quarters (10 symbols apart), then the (0, 0) and (1, 1)
    corners of each quarter (5 symbols apart).
    """
    masks = _lane_masks.get(nbytes)
    if masks is None:
        lanes = ((1 << 8 * nbytes) - 1) // 0xFFFFFFFF  # 1 in the low bit of every block
        masks = _lane_masks[nbytes] = (0x00000F0F * lanes, 0x00330033 * lanes)
    t = (symbols >> 20 ^ symbols) & masks[0]
    symbols ^= t | t << 20
    t = (symbols >> 10 ^ symbols) & masks[1]
    return symbols ^ (t | t << 10)


_whitening_cache: dict[bool, list[int | None]] = {
    il: [None] * (_LAYOUT[MAX_PSDU][0] + 1) for il in (False, True)
}


def _whitening(blocks: int, interleave: bool) -> int:
    """PN9 over blocks 1.. of a coded frame, in symbol (pre-interleaver) order."""
    cache = _whitening_cache[interleave]
    mask = cache[blocks]
    if mask is None:
        mask = pn9(32 * blocks - 32)
        if interleave:
            mask = _interleave(mask, 4 * blocks)
        cache[blocks] = mask
    return mask


def ppdu_bits(psdu_len: int, cfg: PhyConfig) -> int:
    """Bits on air of a PPDU with a ``psdu_len``-octet PSDU (for airtime)."""
    shr = 8 * cfg.preamble_octets + 16
    if cfg.fec == "none":
        return shr + 16 + 8 * psdu_len
    layout = _LAYOUT[psdu_len] if 0 <= psdu_len <= MAX_PSDU else _coded_layout(psdu_len)
    return shr + 32 * layout[0]


# -- encoder --------------------------------------------------------------------------------


def encode_ppdu(psdu: bytes | bytearray | memoryview, cfg: PhyConfig) -> bytes:
    """On-air bits of a PPDU carrying ``psdu`` (FCS included), packed in air order."""
    length = len(psdu)
    if not cfg.fcs_octets <= length <= MAX_PSDU:
        raise ValueError(f"PSDU of {length} octets: must be {cfg.fcs_octets}..{MAX_PSDU}")
    phr = cfg._phr | length
    air = bytes(psdu).translate(REVERSE)
    if cfg.fec == "none":
        body = int.from_bytes(air, "big")
        if cfg.whiten:
            body ^= pn9(8 * length)
        return cfg._shr + (phr << 8 * length | body).to_bytes(2 + length, "big")
    blocks, pad = _LAYOUT[length]
    symbols = CODES[cfg.fec].encode(phr.to_bytes(2, "big") + air) << 2 * pad
    symbols |= _PAD_SYMBOLS[cfg.fec][pad]
    if cfg.whiten:
        mask = _whitening_cache[cfg.interleave][blocks]
        symbols ^= _whitening(blocks, cfg.interleave) if mask is None else mask
    if cfg.interleave:
        symbols = _interleave(symbols, 4 * blocks)
    return cfg._shr + symbols.to_bytes(4 * blocks, "big")


# -- receiver -------------------------------------------------------------------------------

_SFD_OCTETS = {
    sfd: (SFD[sfd, False].to_bytes(2, "big"), SFD[sfd, True].to_bytes(2, "big")) for sfd in (0, 1)
}


def _find_sfd(bits: bytes, sfd: int) -> tuple[bytes, bool]:
    """The octets after the first SFD, and whether it is the coded one."""
    uncoded, coded = _SFD_OCTETS[sfd]
    # Common case: an octet-aligned SFD after a clean preamble. No window that starts in a
    # clean preamble equals an SFD (tests/test_sun_fsk.py checks it), so this one is first.
    i = bits.find(coded)
    if i >= 0 and bits.count(PREAMBLE_OCTET, 0, i) == i:
        return bits[i + 2 :], True
    i = bits.find(uncoded)
    if i >= 0 and bits.count(PREAMBLE_OCTET, 0, i) == i:
        return bits[i + 2 :], False
    n = 8 * len(bits)
    value = int.from_bytes(bits, "big")
    mask = (1 << n) - 1
    best = None
    for shift in range(8):
        shifted = (value << shift & mask).to_bytes(len(bits), "big")
        for is_coded, pattern in enumerate((uncoded, coded)):
            i = shifted.find(pattern)
            # The shift appends zero bits at the end: a match must lie wholly in the input.
            if i >= 0 and 8 * i + shift + 16 <= n and (best is None or 8 * i + shift < best[0]):
                best = (8 * i + shift, is_coded)
    if best is None:
        raise NoSfd(f"no SFD (phySunFskSfd {sfd}) in {n} bits")
    rest = n - best[0] - 16
    after = (value & (1 << rest) - 1) >> (rest & 7)
    return after.to_bytes(rest >> 3, "big"), bool(best[1])


def _decode_uncoded(buf: bytes) -> Reception:
    if len(buf) < 2:
        raise Truncated("input ends inside the PHR")
    phr = Phr.parse(int.from_bytes(buf[:2], "big"))
    length = phr.length
    if len(buf) < 2 + length:
        raise Truncated(f"PHR announces {length} octets, {len(buf) - 2} follow")
    psdu = buf[2 : 2 + length]
    if phr.whitened:
        psdu = (int.from_bytes(psdu, "big") ^ pn9(8 * length)).to_bytes(length, "big")
    return _checked(Reception(psdu.translate(REVERSE), phr.fcs_octets, phr.whitened, False, 0))


# CRC-32 of any message followed by its own CRC-32 (low byte first): one pass, no slicing.
# It holds for the FCS-32 of an MPDU of at least 4 octets before its FCS (radio.fcs.fcs32).
_CRC32_RESIDUE = 0x2144DF1C


def _checked(rx: Reception) -> Reception:
    if fcs_ok(rx.psdu, rx.fcs_octets):
        return rx
    if rx.corrected_bits:
        raise FecFailure(f"FCS mismatch after correcting {rx.corrected_bits} bits", reception=rx)
    raise BadFcs(f"FCS-{8 * rx.fcs_octets} mismatch", reception=rx)


class _Receiver:
    """Receiver of coded frames for one (phyFskFecScheme, interleaving) pair."""

    def __init__(self, code: ConvCode, interleave: bool) -> None:
        self.code = code
        self.interleave = interleave

    def symbols(self, raw: bytes, whitened: bool) -> int:
        """Received blocks as symbols in time order, de-whitened from block 1 on if asked."""
        symbols = int.from_bytes(raw, "big")
        if whitened:
            symbols ^= pn9(8 * len(raw) - 32)
        return _interleave(symbols, len(raw)) if self.interleave else symbols

    def decode(self, buf: bytes) -> Reception:
        """First exactly: if the received word is a codeword (pad ignored), it is the ML
        decision; otherwise Viterbi."""
        code = self.code
        n = len(buf)
        if n < 4:
            raise Truncated("input ends inside the coded PHR")
        nbytes = n & ~3 if n <= _MAX_CODED else _MAX_CODED
        if nbytes < 8:
            return _checked(self._viterbi(buf))
        symbols = int.from_bytes(buf if nbytes == n else buf[:nbytes], "big")
        if self.interleave:
            symbols = _interleave(symbols, nbytes)
        # The PHR by inversion of symbols 0..15 (+ delay). Block 0 is not whitened, and the
        # two PN9 bits over symbol 16 are equal, so NRNSC's inverse (their XOR) is the same.
        first = symbols >> 8 * nbytes - 32 - 2 * code.delay & 0xFFFFFFFF
        phr = int.from_bytes(code.invert(first.to_bytes(4, "big")), "big")
        length = phr & 0x7FF
        fcs_octets = 2 if phr & 0x1000 else 4
        blocks, pad = _LAYOUT[length]
        if phr >> 15 or length < fcs_octets or 4 * blocks > nbytes:
            return _checked(self._viterbi(buf))
        if 4 * blocks < nbytes:
            symbols >>= 8 * nbytes - 32 * blocks
        whitened = bool(phr & 0x800)
        if whitened:
            mask = _whitening_cache[self.interleave][blocks]
            symbols ^= _whitening(blocks, self.interleave) if mask is None else mask
        data = code.decode_exact(symbols.to_bytes(4 * blocks, "big"), pad)
        if data is None:
            return _checked(self._viterbi(buf))
        psdu = data[2:].translate(REVERSE)
        rx = Reception(psdu, fcs_octets, whitened, True, 0)
        if fcs_octets == 4 and length >= 8 and crc32(psdu) == _CRC32_RESIDUE:
            return rx  # (a shorter MPDU's FCS-32 is over it zero-padded: _checked)
        return _checked(rx)

    def _viterbi(self, buf: bytes) -> Reception:
        code = self.code
        phr = Phr.parse(self._viterbi_phr(buf))
        length = phr.length
        blocks, pad = _LAYOUT[length]
        if len(buf) < 4 * blocks:
            raise Truncated(
                f"PHR announces {length} octets ({4 * blocks} coded), {len(buf)} follow"
            )
        received = self.symbols(buf[: 4 * blocks], phr.whitened)
        nsym = 16 * blocks - pad
        decoded = code.viterbi(received.to_bytes(4 * blocks, "big"), nsym)
        if Phr.parse(decoded >> (nsym - 16)) != phr:
            raise FecFailure("the decoded PHR differs from the one that framed the decoding")
        data = (decoded >> TAIL_BITS).to_bytes(2 + length, "big")  # PHR + PSDU
        corrected = (code.encode(data) ^ received >> 2 * pad).bit_count()  # pad excluded
        return Reception(data[2:].translate(REVERSE), phr.fcs_octets, phr.whitened, True, corrected)

    def _viterbi_phr(self, buf: bytes) -> int:
        """PHR from up to 4 blocks: first the whitening bit from block 0, then all of it."""
        code = self.code
        blocks = min(len(buf) >> 2, 4)
        raw = buf[: 4 * blocks]
        first = code.viterbi(self.symbols(raw, False).to_bytes(4 * blocks, "big"), 16, False)
        if blocks == 1:
            return first
        symbols = self.symbols(raw, bool(first >> 11 & 1)).to_bytes(4 * blocks, "big")
        return code.viterbi(symbols, 16 * blocks, terminated=False) >> 16 * (blocks - 1)


_receivers: dict[tuple[str, bool], _Receiver] = {}


def decode_ppdu(
    bits: bytes | bytearray | memoryview, sfd: int = 0, fec: str = "nrnsc", interleave: bool = True
) -> Reception:
    """Receive one PPDU from air-order ``bits``; raises only ``radio.errors.DecodeError``s.

    ``sfd`` is phySunFskSfd; ``fec`` (phyFskFecScheme: "nrnsc" or "rsc") and ``interleave``
    are used only if the SFD says the frame is coded.
    """
    if sfd not in (0, 1):
        raise ValueError(f"sfd (phySunFskSfd) must be 0 or 1, not {sfd!r}")
    buf, coded = _find_sfd(bytes(bits), sfd)
    if not coded:
        return _decode_uncoded(buf)
    receiver = _receivers.get((fec, interleave))
    if receiver is None:
        if fec not in CODES:
            raise ValueError(f"fec must be 'nrnsc' or 'rsc', not {fec!r}")
        receiver = _receivers[fec, bool(interleave)] = _Receiver(CODES[fec], bool(interleave))
    return receiver.decode(buf)


# -- bit string helpers ---------------------------------------------------------------------


def bits_to_str(bits: bytes, nbits: int) -> str:
    """The first ``nbits`` of ``bits`` as '0'/'1' characters in air order."""
    if not 0 <= nbits <= 8 * len(bits):
        raise ValueError(f"nbits={nbits} outside 0..{8 * len(bits)}")
    if nbits == 0:
        return ""
    return format(int.from_bytes(bits, "big"), f"0{8 * len(bits)}b")[:nbits]


def str_to_bits(s: str) -> tuple[bytes, int]:
    """Parse '0'/'1' characters (spaces and underscores ignored): (packed bits, count)."""
    digits = "".join(s.split()).replace("_", "")
    if digits.strip("01"):
        bad = next(c for c in digits if c not in "01")
        raise ValueError(f"bit string may hold only 0 and 1, found {bad!r}")
    n = len(digits)
    if n == 0:
        return b"", 0
    pad = -n % 8
    return int(digits + "0" * pad, 2).to_bytes((n + pad) // 8, "big"), n


def flip_error_bits(bits: bytes, positions: np.ndarray) -> bytes:
    """``flip_bits`` for positions that are distinct and in range, as an error model draws
    them: the few of a typical frame are flipped in Python, without flip_bits' checks (numpy
    min and max cost ~2% of a run)."""
    if len(positions) > 32:
        return flip_bits(bits, positions)
    out = bytearray(bits)
    for p in positions.tolist():
        out[p >> 3] ^= 0x80 >> (p & 7)
    return bytes(out)


def flip_bits(bits: bytes, positions: np.ndarray) -> bytes:
    """``bits`` with the bits at ``positions`` (air order, 0 = MSB of byte 0) inverted.

    A position listed twice flips back, like two errors on the same bit.
    """
    pos = np.asarray(positions, dtype=np.int64)
    if pos.size == 0:
        return bytes(bits)
    if pos.min() < 0 or pos.max() >= 8 * len(bits):
        raise ValueError(f"bit positions must lie in 0..{8 * len(bits) - 1}")
    if pos.size <= 32:
        out = bytearray(bits)
        for p in pos.tolist():
            out[p >> 3] ^= 0x80 >> (p & 7)
        return bytes(out)
    arr = np.frombuffer(bits, dtype=np.uint8).copy()
    np.bitwise_xor.at(arr, pos >> 3, (0x80 >> (pos & 7)).astype(np.uint8))
    return arr.tobytes()
