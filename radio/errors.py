"""Typed decode errors: every decoder in radio/ raises only these (the MAC security procedures
too: `SecurityError` and its kinds).

Each error carries a short, human-readable ``reason``. Errors raised after a PSDU has been
recovered (``BadFcs``, ``FecFailure``) also carry it as ``reception`` so that tools can still
show what arrived.
"""

from __future__ import annotations

from typing import Any


class DecodeError(Exception):
    """Base class of everything a decoder may raise on bad input."""

    def __init__(self, reason: str, reception: Any = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.reception = reception


class NoSfd(DecodeError):
    """No start-of-frame delimiter found in the bit stream."""


class BadPhr(DecodeError):
    """The PHY header is unusable (mode switch, impossible length, ...)."""


class Truncated(DecodeError):
    """The input ends before the frame it announces."""


class FecFailure(DecodeError):
    """The Viterbi decoder corrected bits but the result still fails the FCS."""


class BadFcs(DecodeError):
    """The frame check sequence does not match."""


class BadFrame(DecodeError):
    """Malformed or unsupported MAC header."""


class UnknownPayload(DecodeError):
    """The MAC payload is not a known message (for the payload codecs)."""


class SecurityError(DecodeError):
    """A secured frame (or one that should have been) that the MAC security procedures reject
    (IEEE 802.15.4-2006 7.5.8.2.3; the standard's status in each subclass)."""


class MicFailure(SecurityError):
    """The CCM* inverse transformation failed: the MIC does not match (SECURITY_ERROR)."""


class Replay(SecurityError):
    """The frame counter is not above the last one accepted from its sender: a replayed or
    stale frame (COUNTER_ERROR)."""


class UnavailableKey(SecurityError):
    """No key for the frame's key identifier, or no device descriptor for its sender
    (UNAVAILABLE_KEY)."""


class ImproperSecurityLevel(SecurityError):
    """The frame is secured less than the receiver requires, or not at all
    (IMPROPER_SECURITY_LEVEL)."""


class UnsupportedSecurity(SecurityError):
    """A secured frame at a device without security (UNSUPPORTED_SECURITY)."""
