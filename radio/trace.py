"""Reading traces: every frame of a TAP pcap decoded as far as the MAC layer goes.

A frame that failed its FCS is parsed as received: its header may itself hold the bit errors,
so its addresses are not to be trusted (``fcs_ok`` says which frames those are). The payload
is left as octets for the layer above (``devices.messages`` reads the DR messages).

A secured frame's payload is as sent: in the clear under the MIC-only levels, encrypted under
the ENC ones. Given ``keys`` (by key index) and the senders' extended addresses (``extended``,
from a short address), the reader checks each MIC with CCM* and decrypts (``mic_ok``); under
key identifier mode 0 it tries every key, as Wireshark does.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from radio.errors import DecodeError, MicFailure
from radio.fcs import append_fcs, fcs_ok
from radio.mac import AddrMode, FrameType, KeyIdMode, MacFrame, SecurityLevel, decode_mpdu
from radio.pcap import PcapReader, TapRecord
from radio.security import CcmStar, unsecure_mpdu

Keys = Mapping[int, bytes]  # by key index
Extended = Callable[[int], int | None]  # a short address's extended address (None: no node's)

MAC_TYPES = {
    FrameType.BEACON: "beacon",
    FrameType.DATA: "data",
    FrameType.ACK: "ack",
    FrameType.COMMAND: "mac-command",
}


@dataclass(slots=True)
class CapturedFrame:
    """One captured frame, decoded as far as the MAC header."""

    index: int  # 1-based, in file order
    t_s: float
    channel: int | None
    rss_dbm: float | None
    lqi: int | None
    length: int  # MPDU octets, FCS included
    fcs_ok: bool | None  # None: captured without an FCS
    start_s: float | None = None  # start and end of the frame on the air (TAP TLVs 5, 6)
    end_s: float | None = None
    mac_type: str | None = None
    seq: int | None = None
    pan: int | None = None
    src: int | None = None
    dst: int | None = None
    payload: bytes | None = None  # of a data frame (in the clear when it could be decrypted)
    error: str | None = None  # why decoding stopped short
    security: str | None = None  # e.g. "MIC-32 fc=17 key=1"; None: not secured
    mic_ok: bool | None = None  # None: not secured, or no key to check it with


def decode_record(
    index: int, record: TapRecord, keys: Keys | None = None, extended: Extended | None = None
) -> CapturedFrame:
    """The MAC header and payload of one record (checked and decrypted with ``keys``)."""
    n = record.fcs_octets
    mpdu = record.mpdu
    f = CapturedFrame(
        index, record.t_s, record.channel, record.rss_dbm, record.lqi, len(mpdu), None,
        record.start_s, record.end_s,
    )  # fmt: skip
    if n:
        f.fcs_ok = len(mpdu) >= n and fcs_ok(mpdu, n)
        body = mpdu[:-n]
    else:
        body, n = mpdu, 4
    # A frame that failed its FCS is parsed as received, under a recomputed FCS.
    mpdu = mpdu if f.fcs_ok else append_fcs(body, n)
    try:
        mac = decode_mpdu(mpdu, n)
    except DecodeError as e:
        f.error = f"MAC: {e.reason}"
        return f
    if mac.security is not None:
        aux = mac.security
        key = f" key={aux.key_index}" if aux.key_index is not None else ""
        f.security = f"{SecurityLevel(aux.level).name} fc={aux.frame_counter}{key}"
        if keys:
            mac = _unsecured(f, mac, mpdu, n, keys, extended)
    f.mac_type = MAC_TYPES[mac.frame_type]
    f.seq, f.src, f.dst = mac.seq, mac.src_addr, mac.dst_addr
    f.pan = mac.dst_pan if mac.dst_pan is not None else mac.src_pan
    if mac.frame_type == FrameType.DATA:
        f.payload = mac.payload
    return f


def _unsecured(
    f: CapturedFrame, mac: MacFrame, mpdu: bytes, n: int, keys: Keys, extended: Extended | None
) -> MacFrame:
    """``mac`` with its MIC checked (``f.mic_ok``) and its payload decrypted if it can be."""
    aux = mac.security
    assert aux is not None
    src = mac.src_addr
    source = None
    if src is not None and mac.src_mode == AddrMode.EXTENDED:
        source = src
    elif src is not None and extended is not None:
        source = extended(src)
    if source is None:
        f.error = "security: no extended source address for the nonce"
        return mac
    if aux.key_id_mode == KeyIdMode.IMPLICIT:
        candidates = list(keys.values())
    elif aux.key_index is not None and aux.key_index in keys:
        candidates = [keys[aux.key_index]]
    else:
        f.error = f"security: no key of index {aux.key_index}"
        return mac
    for key in candidates:
        try:
            clear = unsecure_mpdu(mpdu, CcmStar(key), source, n)
        except MicFailure:
            continue
        except DecodeError as e:
            f.error = f"security: {e.reason}"
            return mac
        f.mic_ok = SecurityLevel(aux.level).mic_octets > 0 or None
        return clear
    f.mic_ok = False
    return mac


class TraceReader:
    """The frames of a TAP pcap, decoded; ``truncated`` once a cut-short last record was met.
    Raises `radio.pcap.PcapError` for a file that is not such a trace."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        keys: Keys | None = None,
        extended: Extended | None = None,
    ) -> None:
        self._reader = PcapReader(path)
        self._keys = keys
        self._extended = extended

    @property
    def truncated(self) -> bool:
        return self._reader.truncated

    def __iter__(self) -> Iterator[CapturedFrame]:
        for i, record in enumerate(self._reader, 1):
            yield decode_record(i, record, self._keys, self._extended)


def transmission_key(f: CapturedFrame) -> tuple[int, int, int]:
    """What tells one transmission from another in a trace: the capture's own metadata (end
    and start of the frame on the air, in ns, and the channel), never the frame's header,
    which in a frame that failed its FCS may hold the bit errors. Every receiver's copy of
    one transmission has the same key."""
    end = f.t_s if f.end_s is None else f.end_s
    start = end if f.start_s is None else f.start_s
    return round(end * 1e9), -1 if f.channel is None else f.channel, round(start * 1e9)
