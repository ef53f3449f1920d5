"""Bit errors from a frame's SINR to the positions of its flipped bits: binary FSK (the SUN FSK
PHY, below) and the 2.4 GHz O-QPSK PHY (the building's meters, `ber_oqpsk`).

Detection is non-coherent binary FSK (Table I: 50 kbit/s, modulation index h = 1). The two
tones sit h x R_b = 50 kHz = 1/T apart. Non-coherent orthogonality (the correlation of the
two tones vanishes for any carrier phase) needs a spacing of a multiple of 1/T, while coherent
detection would need only 1/(2T) (h = 0.5, MSK). So h = 1 is the smallest index for which the
classic result holds: P_b = 0.5 exp(-Eb / 2N0).

Eb/N0 from SINR: the SINR is measured in the noise bandwidth B (the thermal noise is kTB + NF),
and Eb = S / R_b, so Eb/N0 = SINR x B / R_b. Here R_b is the channel (coded) bit rate, one bit
per FSK symbol: Eb is the energy per coded bit, and the errors are on coded bits, which the
receiver's FEC then has to correct. With B = 100 kHz and R_b = 50 kbit/s, Eb/N0 = 2 x SINR.

Block fading: the gain is constant over a frame, so given the frame's SINR its bits err
independently with the AWGN probability. The number of errors is Binomial(nbits, ber) and the
positions are uniform without replacement: drawn exactly, and cheaply when there are none.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from radio.channel import BLOCK, BlockSampler

# Up to this mean error count, the count is drawn by inverting the binomial CDF from one
# uniform (a few Python steps, and one comparison for an error-free frame) and the positions
# by rejection; above it, one Bernoulli comparison per bit over a block of uniforms (about
# 2 us whatever the count) is cheaper.
_INVERSION_MEAN = 4.0
# Up to this many errors the positions are drawn by rejection into a set from uniforms.
_REJECTION_MAX = 32

_EMPTY = np.empty(0, dtype=np.int64)
_EMPTY.flags.writeable = False


class ErrorModelError(ValueError):
    """Bad input to the error model (negative power, overlap outside [0, 1], ...)."""


def ber_bfsk_noncoherent(ebn0: float | np.ndarray) -> float | np.ndarray:
    """Bit error probability of non-coherent binary FSK in AWGN; ``ebn0`` linear."""
    return 0.5 * np.exp(-0.5 * np.asarray(ebn0)) if np.ndim(ebn0) else 0.5 * math.exp(-0.5 * ebn0)


def ber_bfsk_noncoherent_rayleigh(mean_ebn0: float | np.ndarray) -> float | np.ndarray:
    """The same averaged over Rayleigh fading of mean ``mean_ebn0`` (linear): 1 / (2 + mean)."""
    return 1.0 / (2.0 + np.asarray(mean_ebn0)) if np.ndim(mean_ebn0) else 1.0 / (2.0 + mean_ebn0)


def ebn0_from_sinr(
    sinr: float | np.ndarray, bandwidth_hz: float = 100e3, bit_rate_bps: float = 50e3
) -> float | np.ndarray:
    """Eb/N0 = SINR x B / R_b (all linear): SINR in the noise bandwidth B, R_b the bit rate."""
    if not (bandwidth_hz > 0 and bit_rate_bps > 0):
        raise ErrorModelError(
            f"bandwidth and bit rate must be > 0, got {bandwidth_hz}, {bit_rate_bps}"
        )
    return sinr * (bandwidth_hz / bit_rate_bps)


def overlap_fraction(start: float, end: float, other_start: float, other_end: float) -> float:
    """The fraction of the frame [start, end) during which [other_start, other_end) is on air."""
    if not end > start:
        raise ErrorModelError(f"a frame must end after it starts, got [{start}, {end})")
    return max(0.0, min(end, other_end) - max(start, other_start)) / (end - start)


def sinr(
    signal_mw: float, noise_mw: float, interferers: Iterable[tuple[float, float]] = ()
) -> float:
    """S / (N + sum I_k x overlap_k): each interferer's power at this receiver, weighted by
    the fraction of the frame's airtime it overlaps (its energy spread over the frame)."""
    if not signal_mw >= 0.0:
        raise ErrorModelError(f"signal power must be >= 0 mW, got {signal_mw}")
    if not noise_mw > 0.0:
        raise ErrorModelError(f"noise power must be > 0 mW, got {noise_mw}")
    total = noise_mw
    for power_mw, overlap in interferers:
        if not power_mw >= 0.0:
            raise ErrorModelError(f"interferer power must be >= 0 mW, got {power_mw}")
        if not 0.0 <= overlap <= 1.0:
            raise ErrorModelError(f"overlap fraction must be in [0, 1], got {overlap}")
        total += power_mw * overlap
    return signal_mw / total


def _error_positions(
    nbits: int,
    ber: float,
    uniform: Callable[[], float],
    uniforms: Callable[[int], np.ndarray],
    rng: np.random.Generator,
) -> np.ndarray:
    """Sorted distinct error positions: count ~ Binomial(nbits, ber), positions uniform."""
    if not isinstance(nbits, int | np.integer) or isinstance(nbits, bool) or nbits < 0:
        raise ErrorModelError(f"nbits must be an int >= 0, got {nbits!r}")
    if not 0.0 <= ber <= 1.0:
        raise ErrorModelError(f"ber must be in [0, 1], got {ber!r}")
    if ber == 0.0 or nbits == 0:
        return _EMPTY
    if ber == 1.0:
        return np.arange(nbits, dtype=np.int64)
    if nbits * ber > _INVERSION_MEAN:
        # Each bit errs independently: exactly the binomial count and uniform positions.
        return (uniforms(nbits) < ber).nonzero()[0]
    # Inversion: P(0 errors) = (1 - ber)^nbits, so the common error-free frame costs one
    # uniform from a block and one comparison; otherwise walk up the CDF from the same u.
    pmf = math.exp(nbits * math.log1p(-ber))
    u = uniform()
    if u < pmf:
        return _EMPTY
    return _inverted(nbits, ber, pmf, u, uniform, rng)


def _inverted(
    nbits: int,
    ber: float,
    pmf: float,
    u: float,
    uniform: Callable[[], float],
    rng: np.random.Generator,
) -> np.ndarray:
    """The error positions of a frame with at least one error: the count by walking up the
    binomial CDF from ``u`` (``pmf`` = P(0 errors) <= u), then the positions."""
    ratio = ber / (1.0 - ber)
    cdf, count = pmf, 0
    while u >= cdf and count < nbits and pmf > 0.0:
        count += 1
        pmf *= (nbits - count + 1) / count * ratio
        cdf += pmf
    if count <= _REJECTION_MAX and 4 * count <= nbits:
        # Distinct positions by rejection: uniform over all subsets of that size. u < 1 and
        # nbits << 2**52, so int(u * nbits) < nbits.
        chosen: set[int] = set()
        while len(chosen) < count:
            chosen.add(int(uniform() * nbits))
        return np.array(sorted(chosen), dtype=np.int64)
    positions = rng.choice(nbits, size=count, replace=False)
    positions.sort()
    return positions.astype(np.int64, copy=False)


def draw_error_positions(rng: np.random.Generator, nbits: int, ber: float) -> np.ndarray:
    """Sorted unique positions of the bits a frame of ``nbits`` bits loses at bit error rate
    ``ber``: exact (count binomial, positions uniform without replacement). An error-free
    result is a shared read-only empty array."""
    try:
        ber = float(ber)
    except (TypeError, ValueError):
        raise ErrorModelError(f"ber must be a number in [0, 1], got {ber!r}") from None
    return _error_positions(nbits, ber, rng.random, rng.random, rng)


class BitErrorChannel:
    """The medium's error model for one receiver stream: SINR -> BER -> error positions, with
    its uniforms drawn in blocks so an error-free frame costs about a microsecond."""

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        bandwidth_hz: float = 100e3,
        bit_rate_bps: float = 50e3,
        block: int = BLOCK,
    ) -> None:
        self._rng = rng
        self._ebn0_per_sinr = float(ebn0_from_sinr(1.0, bandwidth_hz, bit_rate_bps))
        self._uniform = _uniform_sampler(rng, block)
        self._uniforms = _UniformBlock(rng, 16 * block)

    def ber(self, sinr: float) -> float:
        """Coded-bit error probability at this SINR (linear)."""
        if not sinr >= 0.0:
            raise ErrorModelError(f"sinr must be >= 0, got {sinr}")
        return 0.5 * math.exp(-0.5 * sinr * self._ebn0_per_sinr)

    def error_positions(self, nbits: int, ber: float) -> np.ndarray:
        """As ``draw_error_positions``, from this channel's streams."""
        return _error_positions(nbits, ber, self._uniform.next, self._uniforms.take, self._rng)

    def errors_at(self, nbits: int, sinr: float) -> np.ndarray:
        """Error positions of a frame of ``nbits`` coded bits received at ``sinr`` (linear)."""
        if not sinr >= 0.0:
            raise ErrorModelError(f"sinr must be >= 0, got {sinr}")
        ber = 0.5 * math.exp(-0.5 * sinr * self._ebn0_per_sinr)
        if ber == 0.0:
            return _EMPTY  # a strong link: exp underflows, no draw (as in _error_positions)
        if type(nbits) is int and nbits > 0 and nbits * ber <= _INVERSION_MEAN:
            # The medium's case on every frame, inlined for speed (the same draws, in the
            # same order, as _error_positions).
            pmf = math.exp(nbits * math.log1p(-ber))
            u = self._uniform.next()
            if u < pmf:
                return _EMPTY
            return _inverted(nbits, ber, pmf, u, self._uniform.next, self._rng)
        return _error_positions(nbits, ber, self._uniform.next, self._uniforms.take, self._rng)


# IEEE 802.15.4-2006 E.4.1.8 (the formula of ns-3's LrWpanErrorModel): the BER of the 2.4 GHz
# O-QPSK PHY in AWGN, its 16 quasi-orthogonal 32-chip symbols detected non-coherently:
#     BER = 8/15 x 1/16 x sum_{k=2}^{16} (-1)^k C(16, k) exp(20 SINR (1/k - 1))
# As (coefficient, exponent per unit SINR) pairs, k = 2 first: that term decays slowest.
_OQPSK_TERMS = tuple(
    ((-1) ** k * math.comb(16, k) * 8.0 / 15.0 / 16.0, 20.0 * (1.0 / k - 1.0)) for k in range(2, 17)
)
# Beyond this SINR even the k = 2 term, exp(-10 SINR), underflows to 0: so does the BER.
_OQPSK_UNDERFLOW_SINR = 745.2 / 10.0


# From this SINR on the terms' magnitudes fall with k (each ratio (16 - k) / (k + 1) x
# exp(-20 SINR / (k (k + 1))) is below 1 for SINR > 0.91), so the alternating sum may stop at
# its first term below a 1e-17 part of the sum: what it leaves is smaller still.
_OQPSK_ALTERNATING_SINR = 1.0


def ber_oqpsk(sinr: float) -> float:
    """Bit error probability of the 2.4 GHz O-QPSK PHY at ``sinr`` (linear), by the
    standard's formula (802.15.4-2006 E.4.1.8); 0.5 at no signal."""
    if not sinr >= 0.0:
        raise ErrorModelError(f"sinr must be >= 0, got {sinr}")
    if sinr > _OQPSK_UNDERFLOW_SINR:
        return 0.0
    ber = 0.0
    if sinr >= _OQPSK_ALTERNATING_SINR:
        for coefficient, exponent in _OQPSK_TERMS:
            term = coefficient * math.exp(exponent * sinr)
            ber += term
            if -1e-17 * ber < term < 1e-17 * ber:
                break
        return min(ber, 0.5)
    for coefficient, exponent in _OQPSK_TERMS:
        ber += coefficient * math.exp(exponent * sinr)
    return min(max(ber, 0.0), 0.5)


def ber_oqpsk_full(sinr: float) -> float:
    """`ber_oqpsk` summing all fifteen terms (the checked path of its early stop)."""
    if sinr > _OQPSK_UNDERFLOW_SINR:
        return 0.0
    ber = math.fsum(c * math.exp(e * sinr) for c, e in _OQPSK_TERMS)
    return min(max(ber, 0.0), 0.5)


class OqpskErrorChannel:
    """The medium's error model of the O-QPSK PHY for one receiver stream: SINR -> BER
    (`ber_oqpsk`) -> error positions, each bit of the PPDU independently (as ns-3 does), with
    uniforms drawn in blocks. The SINR is the one the formula takes: signal over noise and
    interference in the 2 MHz channel."""

    def __init__(self, rng: np.random.Generator, *, block: int = BLOCK) -> None:
        self._rng = rng
        self._uniform = _uniform_sampler(rng, block)
        self._uniforms = _UniformBlock(rng, 16 * block)

    def ber(self, sinr: float) -> float:
        return ber_oqpsk(sinr)

    def errors_at(self, nbits: int, sinr: float) -> np.ndarray:
        """Error positions of a PPDU of ``nbits`` bits received at ``sinr`` (linear)."""
        ber = ber_oqpsk(sinr)
        if ber == 0.0:
            return _EMPTY
        if type(nbits) is int and nbits > 0 and nbits * ber <= _INVERSION_MEAN:
            # As BitErrorChannel.errors_at: the same draws as _error_positions, inlined.
            pmf = math.exp(nbits * math.log1p(-ber))
            u = self._uniform.next()
            if u < pmf:
                return _EMPTY
            return _inverted(nbits, ber, pmf, u, self._uniform.next, self._rng)
        return _error_positions(nbits, ber, self._uniform.next, self._uniforms.take, self._rng)


def _uniforms(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.random(n)


class _UniformBlock:
    """``n`` uniforms at a time from a block of ``size`` set aside in the stream: its draws
    are made as they are taken, from a copy of the generator as it was where the block starts
    (the generator itself skipped past the block, ``advance``), so a receiver keeps a state of
    a few dozen bytes, not ``size`` doubles (8 KB a house, 512 KB a controller). A uniform
    double is one 64-bit draw, so the values are those of ``rng.random(size)`` drawn there.
    A bit generator that cannot advance has its block drawn and kept."""

    __slots__ = ("_rng", "_size", "_block", "_at", "_end")

    def __init__(self, rng: np.random.Generator, size: int) -> None:
        self._rng, self._size = rng, size
        self._block: Any = None  # a generator at the block's next draw, or the block drawn
        self._at = self._end = 0

    def take(self, n: int) -> np.ndarray:
        at = self._at
        if at + n > self._end:
            if n > self._size:
                return self._rng.random(n)
            self._block, at, self._end = _set_aside(self._rng, self._size), 0, self._size
        self._at = at + n
        block = self._block
        if isinstance(block, np.ndarray):
            return block[at : at + n]
        return block.random(n)


def _uniform_sampler(rng: Any, block: int) -> BlockSampler | _SetAsideUniforms:
    """Single uniforms ``block`` at a time: kept in a block (fast per draw: a controller's,
    which draws one a frame), or, from a stream that can set draws aside (``ahead``: emu's
    parked streams, for the radios a run has by the hundred thousand, which draw seldom),
    drawn one by one from a set-aside block, which keeps no values. The same values."""
    if hasattr(rng, "ahead"):
        return _SetAsideUniforms(rng, block)
    return BlockSampler(_uniforms, rng, block)


class _SetAsideUniforms:
    """``BlockSampler(_uniforms, rng, block)``'s floats, from blocks set aside in the stream
    (`_set_aside`) and drawn as they are wanted."""

    __slots__ = ("_rng", "_block", "_ahead", "_left")

    def __init__(self, rng: Any, block: int) -> None:
        self._rng, self._block = rng, block
        self._ahead: Any = None
        self._left = 0

    def next(self) -> float:
        if not self._left:
            self._ahead, self._left = _set_aside(self._rng, self._block), self._block
        self._left -= 1
        return float(self._ahead.random())

    __call__ = next


def _set_aside(rng: Any, n: int) -> Any:
    """The next ``n`` uniforms of ``rng``, to be drawn later: a generator at them (``rng`` is
    moved past them), or, when the bit generator cannot advance, the uniforms drawn now."""
    ahead = getattr(rng, "ahead", None)
    if ahead is not None:  # a stream that does it itself (emu's parked streams)
        return ahead(n)
    bits = rng.bit_generator
    if not isinstance(bits, np.random.PCG64 | np.random.PCG64DXSM):  # one draw, one step
        return rng.random(n)
    now = bits.state
    copy = np.random.Generator(type(bits)(0))
    copy.bit_generator.state = now
    bits.advance(n)
    moved = bits.state
    moved["has_uint32"], moved["uinteger"] = now["has_uint32"], now["uinteger"]
    bits.state = moved  # (advance forgets a buffered 32-bit half: the copy's, not ours)
    return copy
