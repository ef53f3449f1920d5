"""Cumulative energy of each cluster at every sampling instant, for the summary's faults block.

At each instant the cluster ledger's integrals (consumed, limit and overload energy from 0)
are read as they stand then, without advancing the ledger: consumption is piecewise constant,
so the integral up to ``t`` is the integral up to the ledger's last change plus the current
power times the time since. The values are exact, and reading them changes nothing.
"""

from __future__ import annotations

import numpy as np

from emu.record.ledger import PowerLedger


def integrals_now(ledger: PowerLedger, t: float) -> tuple[float, float, float]:
    """(consumed, limit, overload) energy of ``ledger`` from its start up to ``t``."""
    dt = max(t - ledger.t, 0.0)
    excess = ledger.consumed_w - ledger.limit_w
    return (
        ledger.consumed_j + ledger.consumed_w * dt,
        ledger.limit_j + ledger.limit_w * dt,
        ledger.overload_j + (excess * dt if excess > 0.0 else 0.0),
    )


class ClusterProbes:
    """Samples ``ledgers`` (by cluster) when ``sample(t)`` is called."""

    def __init__(self, ledgers: dict[int, PowerLedger]) -> None:
        self.ledgers = ledgers
        self.times: list[float] = []
        self.rows: dict[int, list[tuple[float, float, float]]] = {c: [] for c in ledgers}

    def sample(self, t: float) -> None:
        if self.times and self.times[-1] == t:
            return
        self.times.append(t)
        for cluster, ledger in self.ledgers.items():
            self.rows[cluster].append(integrals_now(ledger, t))

    def arrays(self) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """The instants, and per cluster rows (consumed_j, limit_j, overload_j)."""
        times = np.array(self.times, dtype=np.float64)
        return times, {
            c: np.array(r, dtype=np.float64).reshape(-1, 3) for c, r in self.rows.items()
        }
