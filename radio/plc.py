"""The power-line (PLC) backbone between sub-controllers and their parents.

A point-to-point link, one direction: messages (DR payloads, as bytes) are serialised one
after another at ``rate_bps`` (up to 1 Mbit/s in the paper), arrive ``latency_s`` after their
last bit, and are lost with probability ``loss``. Delivery is a callback on the loop, or, for
a receiver on another loop (a cluster run in another process), ``remote(arrival, message)``
called at send time, which must deliver it there at ``arrival``. A link that is ``down`` (an
outage) carries nothing: what is sent meanwhile is lost.

``src`` and ``dst`` are the short addresses of the link's ends, for traces; an ``observer``,
when set, hears of every message at send time: ``observer(link, sent, arrival, message,
lost)`` (the backbone trace, `radio.plc_pcap`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

Observer = Callable[["PlcLink", float, float, bytes, bool], None]


class PlcLink:
    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        deliver: Callable[[bytes], None],
        *,
        rate_bps: float,
        latency_s: float,
        loss: float,
        rng: np.random.Generator,
        remote: Callable[[float, bytes], None] | None = None,
        src: int | None = None,
        dst: int | None = None,
    ) -> None:
        self.loop = loop
        self.deliver = deliver
        self.remote = remote
        self.rate_bps = rate_bps
        self.latency_s = latency_s
        self.loss = loss
        self.rng = rng
        self.src = src
        self.dst = dst
        self.observer: Observer | None = None
        self.busy_until = 0.0
        self.sent = 0
        self.lost = 0
        self.down = False

    def send(self, message: bytes) -> float:
        """Queue ``message``; returns when it arrives (or would have, if lost)."""
        now = self.loop.time()
        if self.down:  # an outage: nothing goes through, nothing is serialised
            self.sent += 1
            self.lost += 1
            if self.observer is not None:
                self.observer(self, now, now + self.latency_s, message, True)
            return now + self.latency_s
        start = max(now, self.busy_until)
        self.busy_until = start + len(message) * 8 / self.rate_bps
        arrival = self.busy_until + self.latency_s
        self.sent += 1
        lost = self.loss > 0.0 and self.rng.random() < self.loss
        if lost:
            self.lost += 1
        elif self.remote is not None:
            self.remote(arrival, message)
        else:
            self.loop.call_at(arrival, self.deliver, message)
        if self.observer is not None:
            self.observer(self, now, arrival, message, lost)
        return arrival
