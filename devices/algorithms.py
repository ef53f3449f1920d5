"""The paper's control algorithms (section 2.2) as pure functions (docs/algorithms.md).

- Bottom layer: `curtail` turns off the smallest number N_off of curtailable loads, taken in
  one global shed order, so that the cluster's demand fits its limit P^s; `IterativeCut` keeps
  the same answer up to date one child report at a time (the iterative algorithm). The order
  is by appliance (every house's first-shed load, then every second-shed one, ...) or by
  house (all of one house's loads, then the next house's): `ShedOrder`.
- Middle and top layers: `allocate` gives the children limits that are closest to their
  consumptions (least squares) and sum to the parent's limit, kept non-negative.
- Tree and schedules: `layers`, `controller_tree`, `tdma_schedule`.

No clock, no I/O, no randomness: every answer is a function of the arguments. Bad input
raises `AlgorithmError` (a `ValueError`) with a message that says what is wrong.

Powers are handled inside in integer milliwatts, so that the full computation (numpy) and the
incremental one (plain Python) add the same numbers in any order and agree bit for bit.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Protocol

import numpy as np

MAX_LOADS_PER_HOUSE = 32  # curtailable loads in one house (bits of a hold mask); the wire has 8
MAX_W = 1e9  # no power beyond 1 GW, so that sums of millions of them in mW stay in int64


_NUMBER = (int, float, np.integer, np.floating)


class AlgorithmError(ValueError):
    """Input that a control algorithm cannot act on (the message says why)."""


def _mw(p_w: float, what: str, bound: float = MAX_W) -> int:
    """A power in W as integer mW, after checking it is a finite number."""
    if not isinstance(p_w, _NUMBER) or isinstance(p_w, bool) or not math.isfinite(p_w):
        raise AlgorithmError(f"{what} must be a finite number of watts, not {p_w!r}")
    if abs(p_w) > bound:
        raise AlgorithmError(f"{what} {p_w!r} W is beyond {bound:g} W")
    return int(round(p_w * 1000))


def _limit_mw(limit_w: float) -> int:
    """A limit in mW; +inf (no limit) and -inf are fine, NaN is not."""
    if not isinstance(limit_w, _NUMBER) or isinstance(limit_w, bool) or math.isnan(limit_w):
        raise AlgorithmError(f"limit_w must be a number of watts, not {limit_w!r}")
    return _mw(min(max(limit_w, -1e15), 1e15), "limit_w", 1e15)  # beyond any sum of demands


# ------------------------------------------------------------------------------------------
# Bottom layer
# ------------------------------------------------------------------------------------------

_ROWS = [struct.Struct(f"={2 + k}q") for k in range(MAX_LOADS_PER_HOUSE + 1)]

# The global shed order of a cluster's curtailable loads. The paper orders appliances by a
# device index, lower priority first, and turns off the N_off lowest; how the houses'
# appliances interleave in that index it leaves open. "appliance": rank-major, every house's
# load 0 (its first to shed), then every house's load 1, ...; "house": house-major, all of one
# house's loads in its shed order, then the next house's, so that a house shed wholly sits at
# its high-priority sum. Within either, houses go in rotated place order (`rotation`).
ShedOrder = Literal["appliance", "house"]


def _flag(d: object, house: int, i: int) -> bool:
    if not isinstance(d, (bool, np.bool_)):
        raise AlgorithmError(f"house {house} load {i} demanded must be a bool, not {d!r}")
    return bool(d)


@dataclass(frozen=True, slots=True)
class HouseState:
    """What a cluster's sub-controller knows of one child house, from its latest report.

    demand_w: everything the users want on, high priority and held-off loads included.
    loads_w, demanded: the house's curtailable loads in its shed order (bit i of a hold mask
    is load i): power when on, and whether the user wants it on (running or held off).
    High-priority power, demand_w less the demanded curtailable loads, is never switched.
    """

    house: int
    demand_w: float
    loads_w: tuple[float, ...] = ()
    demanded: tuple[bool, ...] = ()
    # Derived once here, so that a decision over hundreds of houses touches no per-load Python.
    _demand_mw: int = field(init=False, repr=False, compare=False)
    _bits: int = field(init=False, repr=False, compare=False)  # demanded loads, bit i = load i
    _mw: tuple[int, ...] = field(init=False, repr=False, compare=False)  # 0 if not demanded
    _row: bytes = field(init=False, repr=False, compare=False)  # int64: demand, bits, loads

    def __post_init__(self) -> None:
        setattr_ = object.__setattr__
        h = self.house
        if type(h) is not int:
            if not isinstance(h, (int, np.integer)) or isinstance(h, bool):
                raise AlgorithmError(f"house must be an int, not {h!r}")
            setattr_(self, "house", int(h))
        demand = _mw(self.demand_w, f"house {h} demand_w")
        if demand < 0:
            raise AlgorithmError(f"house {h} demand_w {self.demand_w} is negative")
        loads, demanded = self.loads_w, self.demanded
        if type(loads) is not tuple:
            loads = tuple(loads)
            setattr_(self, "loads_w", loads)
        if type(demanded) is not tuple or not all(type(d) is bool for d in demanded):
            demanded = tuple(_flag(d, h, i) for i, d in enumerate(demanded))
            setattr_(self, "demanded", demanded)
        k = len(loads)
        if k != len(demanded):
            raise AlgorithmError(
                f"house {h} has {k} load powers but {len(demanded)} demanded flags"
            )
        if k > MAX_LOADS_PER_HOUSE:
            raise AlgorithmError(
                f"house {h} has {k} curtailable loads, at most {MAX_LOADS_PER_HOUSE}"
            )
        try:  # the common case in one pass; the loop below names a bad load
            good = all(map(math.isfinite, loads)) and (
                not loads or (min(loads) >= 0 and max(loads) <= MAX_W)
            )
        except TypeError:
            good = False
        if not good:
            for i, p in enumerate(loads):
                if _mw(p, f"house {h} load {i} power") < 0:
                    raise AlgorithmError(f"house {h} load {i} power {p} W is negative")
        mw = tuple([int(round(p * 1000)) if d else 0 for p, d in zip(loads, demanded)])  # noqa: B905
        setattr_(self, "_demand_mw", demand)
        setattr_(self, "_bits", sum([1 << i for i, d in enumerate(demanded) if d]))
        setattr_(self, "_mw", mw)
        setattr_(self, "_row", _ROWS[k].pack(demand, self._bits, *mw))

    @classmethod
    def from_meter(
        cls, house: int, consumed_w: float, loads: Iterable[tuple[float, bool, bool]]
    ) -> HouseState:
        """From a meter report: consumption and (power_w, demanded, held) per load in shed order.

        The demand is the consumption plus the loads held off that the user still wants.
        """
        try:
            loads = tuple((p, d, held) for p, d, held in loads)
            demand = consumed_w + sum(p for p, d, held in loads if d and held)
        except (TypeError, ValueError):
            raise AlgorithmError(
                f"house {house}: a meter report is a consumption in W and (power_w, demanded, held) per load"
            ) from None
        return cls(house, demand, tuple(p for p, _, _ in loads), tuple(d for _, d, _ in loads))

    @classmethod
    def from_report(
        cls, house: int, consumed_w: int, loads: Sequence[tuple[int, bool, bool]]
    ) -> HouseState:
        """``from_meter`` for a decoded meter report, whose fields the message codec has
        already checked (int watts in range, bool flags): the controller's hot path, so no
        re-validation. Equal to ``from_meter`` on the same input (tested)."""
        held_w = 0
        bits = 0
        mw = []
        for i, (p, d, held) in enumerate(loads):
            if d:
                bits |= 1 << i
                mw.append(p * 1000)
                if held:
                    held_w += p
            else:
                mw.append(0)
        demand_w = consumed_w + held_w
        demand_mw = demand_w * 1000
        state = object.__new__(cls)
        setattr_ = object.__setattr__
        setattr_(state, "house", house)
        setattr_(state, "demand_w", demand_w)
        setattr_(state, "loads_w", tuple([p for p, _, _ in loads]))
        setattr_(state, "demanded", tuple([d for _, d, _ in loads]))
        setattr_(state, "_demand_mw", demand_mw)
        setattr_(state, "_bits", bits)
        setattr_(state, "_mw", tuple(mw))
        setattr_(state, "_row", _ROWS[len(mw)].pack(demand_mw, bits, *mw))
        return state

    @property
    def high_priority_w(self) -> float:
        """Demand that no command may touch: all but the demanded curtailable loads."""
        return (self._demand_mw - sum(self._mw)) / 1000


@dataclass(frozen=True, slots=True)
class Curtailment:
    """A bottom-layer decision.

    n_off: loads held off; masks: house -> hold mask (bit i = i-th curtailable load in the
    house's shed order held off; every house of the cluster is listed, 0 = release all);
    served_w: the predicted cluster consumption, demand less curtailed_w; feasible: False
    when even every curtailable load off does not bring the demand under the limit.
    """

    n_off: int
    masks: dict[int, int]
    served_w: float
    curtailed_w: float
    feasible: bool


class _Cut(NamedTuple):
    """Where the global shed order is cut: k, the flat index of the last load off (-1:
    none): rank x n + rotated house place in appliance order, rotated house place x width +
    rank in house order; the power off and the demand (mW), and the width (most loads in one
    house) of the table it was found in."""

    k: int
    off_mw: int
    demand_mw: int
    feasible: bool
    width: int


def _rotation(rotation: int) -> int:
    if not isinstance(rotation, (int, np.integer)) or isinstance(rotation, bool):
        raise AlgorithmError(f"rotation must be an int, not {rotation!r}")
    return int(rotation)


def _table(states: Sequence[HouseState]) -> np.ndarray:
    """One int64 row per house: demand (mW), demanded bits, demanded load powers (mW)."""
    rows = [s._row for s in states]
    row_len = max(map(len, rows))
    buf = b"".join(rows)
    if len(buf) != len(rows) * row_len:  # houses with fewer loads: pad with loads of 0 W
        buf = b"".join([r + bytes(row_len - len(r)) for r in rows])
    return np.frombuffer(buf, dtype=np.int64).reshape(len(rows), row_len // 8)


def _check_order(order: str) -> ShedOrder:
    if order == "appliance":
        return "appliance"
    if order == "house":
        return "house"
    raise AlgorithmError(f"order must be 'appliance' or 'house', not {order!r}")


def _full_cut(table: np.ndarray, limit_mw: int, rot: int, order: str = "appliance") -> _Cut:
    return (_full_cut_by_house if order == "house" else _full_cut_by_appliance)(
        table, limit_mw, rot
    )


def _full_cut_by_house(table: np.ndarray, limit_mw: int, rot: int) -> _Cut:
    """House order: the cut by whole houses (in rotated place order), then a cumulative sum
    over the cut house's ranks."""
    n, width = table.shape[0], table.shape[1] - 2
    w = max(width, 1)
    demand = int(table[:, 0].sum())
    excess = demand - limit_mw
    if excess <= 0:
        return _Cut(-1, 0, demand, True, width)
    places = np.concatenate((np.arange(rot, n), np.arange(rot)))  # place -> row
    cum = np.cumsum(table[places, 2:].sum(axis=1))
    if cum[-1] < excess:  # every curtailable load off and still over the limit
        return _Cut(n * w - 1, int(cum[-1]), demand, False, width)
    q = int(np.searchsorted(cum, excess))  # the place of the house the cut falls in
    below = int(cum[q - 1]) if q else 0
    ranks = np.cumsum(table[places[q], 2:])
    r = int(np.searchsorted(ranks, excess - below))
    return _Cut(q * w + r, below + int(ranks[r]), demand, True, width)


def _full_cut_by_appliance(table: np.ndarray, limit_mw: int, rot: int) -> _Cut:
    """Appliance order: the cut by whole ranks, then a cumulative sum in the cut rank.

    The global order is rank-major (every house's load 0, then every load 1, ...) and, within
    a rank, by house place rotated: rot, rot + 1, ..., n - 1, 0, ..., rot - 1 (0 <= rot < n).
    """
    n, width = table.shape[0], table.shape[1] - 2
    demand = int(table[:, 0].sum())
    excess = demand - limit_mw
    if excess <= 0:
        return _Cut(-1, 0, demand, True, width)
    below = 0  # power of the ranks wholly off
    for r, rank_mw in enumerate(table[:, 2:].sum(axis=0).tolist()):  # noqa: B007
        if below + rank_mw >= excess:
            break
        below += rank_mw
    else:  # every curtailable load off and still over the limit
        return _Cut(n * max(width, 1) - 1, below, demand, False, width)
    column = table[:, 2 + r]
    cum = np.cumsum(np.concatenate((column[rot:], column[:rot])))
    q = int(np.searchsorted(cum, excess - below))  # the place of the last house to take off
    return _Cut(r * n + q, below + int(cum[q]), demand, True, width)


def _masks(
    bits: np.ndarray, k: int, rot: int, order: str = "appliance", width: int = 1
) -> np.ndarray:
    """Hold masks under the cut k, of the loads in ``bits`` (a mask per house)."""
    n = len(bits)
    if k < 0:
        return np.zeros(n, dtype=np.int64)
    if order == "house":
        # The houses at places before the cut's wholly, the cut's house up to its rank r.
        q, r = divmod(k, max(width, 1))
        masks = np.zeros(n, dtype=np.int64)
        rows = (rot + np.arange(q)) % n
        masks[rows] = bits[rows]
        row = (rot + q) % n
        masks[row] = bits[row] & ((1 << (r + 1)) - 1)
        return masks
    # Appliance order: the loads of the ranks before the cut rank, and the cut rank's load of
    # the houses at places 0 .. q (houses rot .. rot + q, cyclically).
    r, q = divmod(k, n)
    masks = bits & ((1 << r) - 1)
    bit = 1 << r
    end = rot + q + 1
    masks[rot : min(end, n)] |= bits[rot : min(end, n)] & bit
    if end > n:
        masks[: end - n] |= bits[: end - n] & bit
    return masks


_popcount = getattr(np, "bitwise_count", None)  # numpy >= 2


def _n_off(masks: np.ndarray) -> int:
    if _popcount is not None:
        return int(_popcount(masks).sum())
    return sum(map(int.bit_count, masks.tolist()))


def _present(states: Sequence[HouseState]) -> np.ndarray:
    """Every house's loads as a mask (bit i = the house has an i-th curtailable load)."""
    return np.array([(1 << len(s._mw)) - 1 for s in states], dtype=np.int64)


def _check_houses(states: Sequence[HouseState]) -> list[int]:
    houses = [s.house for s in states]
    if len(set(houses)) != len(houses):
        seen: set[int] = set()
        for h in houses:
            if h in seen:
                raise AlgorithmError(f"house {h} appears twice in the cluster state")
            seen.add(h)
    return houses


def curtail(
    states: Sequence[HouseState],
    limit_w: float,
    rotation: int = 0,
    *,
    hold_idle: bool = False,
    order: ShedOrder = "appliance",
) -> Curtailment:
    """The bottom-layer rule: the fewest curtailable loads off, in the global shed order, so
    that the cluster's demand fits ``limit_w`` (all of them off if it cannot fit).

    N_off = argmin_{N_off >= 0} (P^s - sum of the loads kept)^2 subject to sum kept <= P^s,
    kept = the cluster's demand less the first N_off demanded loads of the global order
    (``order``): by appliance, rank first (each house's first-shed load before any second-shed
    load), then house place; by house, house place first, then the house's ranks. House
    places are those in ``states`` rotated by ``rotation`` (place ``rotation mod n`` first).

    The masks hold the demanded loads of that prefix of the order; with ``hold_idle`` they
    hold every load of the prefix, idle ones too (the paper's P^s_e := 0 for every
    ch <= N_off): an idle load held costs its user nothing now and cannot come on before the
    next decision, so the cluster does not drift over its limit in between. ``n_off`` and the
    powers are the same either way.
    """
    if isinstance(states, HouseState):
        raise AlgorithmError("curtail takes a sequence of HouseState, not one")
    if not isinstance(states, (list, tuple)):
        try:
            states = list(states)
        except TypeError:
            raise AlgorithmError("curtail takes a sequence of HouseState") from None
    limit_mw = _limit_mw(limit_w)
    rot = _rotation(rotation)
    order = _check_order(order)
    if not states:
        return Curtailment(0, {}, 0.0, 0.0, limit_mw >= 0)
    try:
        houses = _check_houses(states)
        table = _table(states)
    except (AttributeError, TypeError):
        raise AlgorithmError("curtail takes a sequence of HouseState") from None
    rot %= len(states)
    cut = _full_cut(table, limit_mw, rot, order)
    masks = _masks(table[:, 1], cut.k, rot, order, cut.width)
    n_off = _n_off(masks)
    if hold_idle:
        masks = _masks(_present(states), cut.k, rot, order, cut.width)
    return Curtailment(
        n_off=n_off,
        masks=dict(zip(houses, masks.tolist(), strict=True)),
        served_w=(cut.demand_mw - cut.off_mw) / 1000,
        curtailed_w=cut.off_mw / 1000,
        feasible=cut.feasible,
    )


class Curtailer(Protocol):
    """A bottom-layer decision taken elsewhere (an outside controller): every house's hold
    mask, or None to decide by `curtail` after all. ``decision`` numbers the node's decisions
    (a cluster's cycle); ``rotation`` is the one `curtail` would be given."""

    def __call__(
        self, decision: int, states: list[HouseState], limit_w: float, rotation: int
    ) -> dict[int, int] | None: ...


class IterativeCut:
    """The bottom-layer decision kept up to date one child report at a time.

    The iterative algorithm answers each child right after its report, so the cluster state
    changes one house at a time. `update` replaces one house's state and moves the cut (the
    last load off in the global shed order) forward or back by walking the order from where
    it was, in O(loads crossed); a long walk (a big change) falls back to the full numpy
    computation. After any call, every answer equals what `curtail` gives on `states`,
    ``limit_w`` and ``rotation``. A new limit or rotation (a new period) is `reset`.
    """

    _MAX_WALK = 256  # steps; past this the full computation (about 100 us) is cheaper

    def __init__(
        self,
        states: Sequence[HouseState],
        limit_w: float,
        rotation: int = 0,
        *,
        hold_idle: bool = False,
        order: ShedOrder = "appliance",
    ) -> None:
        self.hold_idle = hold_idle
        self.order = _check_order(order)
        try:
            states = list(states)
        except TypeError:
            states = None  # type: ignore[assignment]
        if states is None or not all(isinstance(s, HouseState) for s in states):
            raise AlgorithmError("IterativeCut takes a sequence of HouseState")
        if not states:
            raise AlgorithmError("IterativeCut needs at least one house")
        self._houses = _check_houses(states)
        self._index = {h: j for j, h in enumerate(self._houses)}
        self._states = list(states)
        self._n = len(states)
        self._limit_mw = _limit_mw(limit_w)
        self._rot = _rotation(rotation) % self._n
        # The cut, set by _full: its prefix length k, the powers it covers, its width (the
        # most loads of any house) and how many loads it turns off.
        self._bits: np.ndarray
        self._k: int
        self._off_mw: int
        self._demand_mw: int
        self._width: int
        self._n_off: int
        self._full()

    # -- state ---------------------------------------------------------------------------
    @property
    def states(self) -> tuple[HouseState, ...]:
        return tuple(self._states)

    @property
    def limit_w(self) -> float:
        return self._limit_mw / 1000

    @property
    def rotation(self) -> int:
        return self._rot

    @property
    def n_off(self) -> int:
        return self._n_off

    @property
    def curtailed_w(self) -> float:
        return self._off_mw / 1000

    @property
    def served_w(self) -> float:
        return (self._demand_mw - self._off_mw) / 1000

    @property
    def feasible(self) -> bool:
        return self._off_mw >= self._demand_mw - self._limit_mw

    # -- operations ----------------------------------------------------------------------
    def reset(self, limit_w: float | None = None, rotation: int | None = None) -> None:
        """A new limit and/or rotation (a new period): recompute the cut in full (numpy)."""
        if limit_w is not None:
            self._limit_mw = _limit_mw(limit_w)
        if rotation is not None:
            self._rot = _rotation(rotation) % self._n
        self._full()

    def update(self, state: HouseState) -> int:
        """A new report of one house: update the cut and return that house's hold mask."""
        if not isinstance(state, HouseState):
            raise AlgorithmError(f"update takes a HouseState, not {type(state).__name__}")
        j = self._index.get(state.house)
        if j is None:
            raise AlgorithmError(f"house {state.house} is not in this cluster")
        old = self._states[j]
        self._states[j] = state
        self._bits[j] = state._bits
        if len(state._mw) > self._width:
            self._width = len(state._mw)
            if self.order == "house":  # the cut's index counts houses in widths: recompute
                self._full()
                return self._mask(j)
        ranks = self._ranks_off(j)  # the house's loads at or before the cut: its first `ranks`
        low = (1 << ranks) - 1
        self._demand_mw += state._demand_mw - old._demand_mw
        self._off_mw += sum(state._mw[:ranks]) - sum(old._mw[:ranks])
        self._n_off += (state._bits & low).bit_count() - (old._bits & low).bit_count()
        if not self._walk():
            self._full()
        return self._mask(j)

    def mask(self, house: int) -> int:
        """The hold mask of ``house`` under the current cut."""
        j = self._index.get(house)
        if j is None:
            raise AlgorithmError(f"house {house} is not in this cluster")
        return self._mask(j)

    def result(self) -> Curtailment:
        """Every house's mask under the current cut, as `curtail` gives it."""
        held = _present(self._states) if self.hold_idle else self._bits
        masks = _masks(held, self._k, self._rot, self.order, self._width)
        return Curtailment(
            self._n_off,
            dict(zip(self._houses, masks.tolist(), strict=True)),
            self.served_w,
            self.curtailed_w,
            self.feasible,
        )

    # -- inside ----------------------------------------------------------------------------
    def _mask(self, j: int) -> int:
        s = self._states[j]
        held = (1 << len(s._mw)) - 1 if self.hold_idle else s._bits
        return held & ((1 << self._ranks_off(j)) - 1)

    def _ranks_off(self, j: int) -> int:
        """How many of house j's shed ranks lie at or before the cut."""
        if self.order == "house":
            if self._k < 0:
                return 0
            q_cut, r_cut = divmod(self._k, self._width)
            place = (j - self._rot) % self._n
            return self._width if place < q_cut else r_cut + 1 if place == q_cut else 0
        r_cut, q_cut = divmod(self._k, self._n)  # k = -1 gives r_cut = -1, q_cut = n - 1
        return r_cut + ((j - self._rot) % self._n <= q_cut)

    def _at(self, k: int) -> tuple[HouseState, int]:
        """The house and rank of position k of the order."""
        n, rot = self._n, self._rot
        if self.order == "house":
            q, r = divmod(k, self._width)
        else:
            r, q = divmod(k, n)
        return self._states[q + rot - n if q + rot >= n else q + rot], r

    def _full(self) -> None:
        table = _table(self._states)
        cut = _full_cut(table, self._limit_mw, self._rot, self.order)
        self._bits = table[:, 1].copy()
        self._k, self._off_mw, self._demand_mw = cut.k, cut.off_mw, cut.demand_mw
        self._width = max(cut.width, 1)
        masks = _masks(self._bits, cut.k, self._rot, self.order, self._width)
        self._n_off = _n_off(masks)

    def _walk(self) -> bool:
        """Move the cut to the shortest prefix of the order whose loads cover the excess
        (or to the end); False if that takes more than _MAX_WALK steps."""
        excess = self._demand_mw - self._limit_mw
        last = self._n * self._width - 1
        k, off, n_off = self._k, self._off_mw, self._n_off
        budget = self._MAX_WALK
        at = self._at
        while off < excess and k < last:  # forward: not enough off yet
            if not budget:
                return False
            budget -= 1
            k += 1
            s, r = at(k)
            if s._bits >> r & 1:
                off += s._mw[r]
                n_off += 1
        while k >= 0:  # back: while the last load off is not needed
            s, r = at(k)
            on = s._bits >> r & 1
            p = s._mw[r] if on else 0
            if off - p < excess:
                break
            if not budget:
                return False
            budget -= 1
            off -= p
            n_off -= on
            k -= 1
        self._k, self._off_mw, self._n_off = k, off, n_off
        return True


# ------------------------------------------------------------------------------------------
# Middle and top layers
# ------------------------------------------------------------------------------------------


def _finite_list(values: Iterable[float], what: str) -> list[float]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise AlgorithmError(f"{what} must be a sequence of numbers, not {values!r}")
    return [float(_check_finite(v, what)) for v in values]


def _check_finite(v: float, what: str) -> float:
    if not isinstance(v, _NUMBER) or isinstance(v, bool):
        raise AlgorithmError(f"{what} must be numbers, not {v!r}")
    if not math.isfinite(v) or abs(v) > 1e15:
        raise AlgorithmError(f"{what} must be finite watts within 1e15 W, not {v!r}")
    return v


def allocate_closed_form(consumptions: Sequence[float], parent_limit: float) -> list[float]:
    """argmin sum (P^s_i - P^c_i)^2 subject to sum P^s_i = P^s: an equal shift of every
    child, P^s_i = P^c_i + (P^s - sum P^c) / n. A limit may come out negative."""
    pc = _finite_list(consumptions, "consumptions")
    ps = float(_check_finite(parent_limit, "parent_limit"))
    if not pc:
        return []
    shift = (ps - math.fsum(pc)) / len(pc)
    return [c + shift for c in pc]


def allocate(consumptions: Sequence[float], parent_limit: float) -> list[float]:
    """The children's limits: the same least squares with every limit kept non-negative.

    That is the Euclidean projection of P^c onto the scaled simplex {x >= 0, sum x = P^s}:
    x_i = max(P^c_i - theta, 0), theta found by sorting (water-filling). When no limit of
    the closed form is negative it is the closed form. No children: no limits. No limit
    above (``parent_limit`` +inf, a building without a threshold): none below either.
    """
    pc = _finite_list(consumptions, "consumptions")
    if parent_limit == math.inf:
        return [math.inf] * len(pc)
    ps = float(_check_finite(parent_limit, "parent_limit"))
    if ps < 0:
        raise AlgorithmError(f"parent_limit {ps} W is negative: no non-negative limits sum to it")
    if not pc:
        return []
    # The level theta is set by the rho largest, rho the last with u_rho > (their sum - P^s)/rho.
    total = 0.0
    theta = 0.0
    for rho, u in enumerate(sorted(pc, reverse=True), start=1):
        total += u
        t = (total - ps) / rho
        if rho > 1 and u <= t:
            break
        theta = t
    return [max(c - theta, 0.0) for c in pc]


# ------------------------------------------------------------------------------------------
# Tree and schedules
# ------------------------------------------------------------------------------------------


def _positive_int(v: object, what: str, minimum: int) -> int:
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < minimum:
        raise AlgorithmError(f"{what} must be an int >= {minimum}, not {v!r}")
    return int(v)


def _ceil_log(n: int, base: int) -> int:
    """ceil(log_base n) in integers: the smallest e with base**e >= n."""
    e, reach = 0, 1
    while reach < n:
        reach *= base
        e += 1
    return e


def layers(n_clusters: int, degree: int | None) -> int:
    """L = ceil(log_D N_g) + 1 controller layers over N_g clusters (section 2.2.2).

    degree None: one top controller over every cluster (2 layers); N_g = 1: centralized, the
    one controller is both top and bottom (1 layer).
    """
    ng = _positive_int(n_clusters, "n_clusters", 1)
    if degree is None:
        return 1 if ng == 1 else 2
    return _ceil_log(ng, _positive_int(degree, "degree", 2)) + 1


@dataclass(frozen=True, slots=True)
class TreeNode:
    """A controller: its layer (1 = top), its index in the layer, and its children's indices
    in the layer below (empty at the bottom layer, whose children are houses)."""

    layer: int
    index: int
    children: tuple[int, ...]


def controller_tree(n_clusters: int, degree: int | None) -> list[list[TreeNode]]:
    """The controller plane, top layer first, ``layers(n_clusters, degree)`` layers.

    Built from the bottom: the N_g clusters, then ceil(K / D) parents over each layer of K,
    each taking a contiguous run of floor(K/M) or ceil(K/M) children (M parents), so the tree
    is balanced and no node has more than D children.
    """
    ng = _positive_int(n_clusters, "n_clusters", 1)
    d = ng if degree is None else _positive_int(degree, "degree", 2)
    levels: list[list[tuple[int, ...]]] = []
    k = ng
    children: list[tuple[int, ...]] = [() for _ in range(ng)]
    while True:
        levels.append(children)
        if k == 1:
            break
        m = -(-k // d)
        children = [tuple(range(p * k // m, (p + 1) * k // m)) for p in range(m)]
        k = m
    n_layers = len(levels)
    return [
        [TreeNode(n_layers - depth, i, ch) for i, ch in enumerate(level)]
        for depth, level in enumerate(levels)
    ][::-1]


def routing_tree(
    nodes: Sequence[int],
    root: int,
    snr_db: Mapping[tuple[int, int], float],
    min_snr_db: float,
    given: Mapping[int, int] | None = None,
) -> dict[int, int]:
    """Each node's parent on its route to ``root`` over a multi-hop mesh.

    ``snr_db[(a, b)]``: the mean SNR of the link between a and b (either order; links are
    symmetric). A link serves when its SNR is at least ``min_snr_db`` (a fade margin). A node
    in ``given`` keeps its parent; every other takes the route of the fewest hops, ties going
    to the route whose weakest link is best, then to the lower parent address. A node no
    route reaches talks to the root directly (its best effort).
    """
    given = dict(given or {})
    members = [_positive_int(n, "nodes", 0) for n in nodes]
    if root in members or len(set(members)) != len(members):
        raise AlgorithmError("the nodes must be distinct and not include the root")
    stray = set(given) - set(members) or {
        p for p in given.values() if p not in members and p != root
    }
    if stray:
        raise AlgorithmError(f"given parents name nodes not in the mesh: {sorted(stray)}")

    def snr(a: int, b: int) -> float:
        return snr_db.get((a, b), snr_db.get((b, a), -math.inf))

    # label: (hops, -weakest link SNR, parent); the root's is (0, -inf)
    label: dict[int, tuple[int, float, int]] = {root: (0, -math.inf, root)}
    for _ in range(len(members) + 1):
        changed = False
        for v in members:
            if v in given:
                p = given[v]
                if p in label:
                    hops, weak, _ = label[p]
                    new = (hops + 1, max(weak, -snr(p, v)), p)
                    if label.get(v) != new:
                        label[v], changed = new, True
                continue
            best = label.get(v)
            for u, (hops, weak, _) in list(label.items()):
                if u == v:
                    continue
                link = snr(u, v)
                if link < min_snr_db:
                    continue
                candidate = (hops + 1, max(weak, -link), u)
                if best is None or candidate < best:
                    best = candidate
            if best is not None and label.get(v) != best:
                label[v], changed = best, True
        if not changed:
            break
    return {v: label[v][2] if v in label else given.get(v, root) for v in members}


class Slot(NamedTuple):
    """One TDMA slot of a superframe.

    direction "up" (feedback) or "down" (response); child: the house or child controller it
    serves; hop 1 or 2. Up: hop 1 leaves the child (to the controller, or to its relay),
    hop 2 is relay -> controller. Down: hop 1 leaves the controller (to the child, or to its
    relay), hop 2 is relay -> child.
    """

    direction: Literal["up", "down"]
    child: int
    hop: int


def tdma_schedule(
    children: Sequence[int],
    order: Literal["baseline", "iterative"],
    relayed: Mapping[int, int] | None = None,
) -> list[Slot]:
    """The superframe of one controller, one control period t0 = len(slots) x T_slot.

    baseline: every uplink in round robin, then every downlink; iterative: each child's
    uplink then its downlink, child by child. A child in ``relayed`` (child -> relay) takes
    two slots each way. Length: 2 x (direct + 2 x relayed); a star's is 2 N.
    """
    kids = [_positive_int(c, "children", 0) for c in children]
    if len(set(kids)) != len(kids):
        raise AlgorithmError("a child appears twice in the schedule")
    relayed = dict(relayed or {})
    stray = set(relayed) - set(kids)
    if stray:
        raise AlgorithmError(f"relayed children {sorted(stray)} are not among the children")
    if order not in ("baseline", "iterative"):
        raise AlgorithmError(f"order must be 'baseline' or 'iterative', not {order!r}")

    def up(c: int) -> list[Slot]:
        return [Slot("up", c, 1), Slot("up", c, 2)] if c in relayed else [Slot("up", c, 1)]

    def down(c: int) -> list[Slot]:
        return [Slot("down", c, 1), Slot("down", c, 2)] if c in relayed else [Slot("down", c, 1)]

    if order == "baseline":
        return [s for c in kids for s in up(c)] + [s for c in kids for s in down(c)]
    return [s for c in kids for s in up(c) + down(c)]
