"""Bounded summaries of the realtime clock readings (lag, skew); no ROS here.

A run of any length keeps, per agent, one :class:`Histogram` per quantity: signed,
log-spaced buckets (relative width ``GROWTH - 1``, 2 %), so memory is bounded by the
number of distinct buckets the values fall in (at most a few hundred between a
microsecond and a minute, whatever the number of ticks), and any quantile is read back
within 2 % of the true value. The exact minimum, maximum, count and mean are kept
beside it. :func:`merge` folds the agents' histograms into the run's.

:class:`SkewEstimator` turns the supervisor's batch receipts into a clock offset that
its own backlog does not inflate: delivery and backlog only ever add to ``receive time -
agent clock``, so the minimum over a window of recent batches is the estimate closest to
the true offset.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FLOOR_S",
    "GROWTH",
    "SKEW_JUDGED_AFTER",
    "SKEW_WINDOW",
    "Histogram",
    "HistogramPool",
    "SkewEstimator",
    "merge",
    "quantiles",
]

GROWTH = 1.02  # bucket edges grow by this factor: quantiles within 2 %
FLOOR_S = 1e-6  # |x| below this counts as 0 (a microsecond: below any clock's resolution)
SKEW_WINDOW = 30  # batches (one per simulated second in realtime) the skew minimum spans:
# one batch in 30 s that came through without delay is enough (a loaded 2-core host
# delayed every batch of one process by over 1 s for 8 s running at N = 128)
# A clock behind the supervisor's is judged once the agent's window holds this many
# batches: a delay has to last that long to look like a drift. An N = 128 run that
# started overloaded (2026-12-25) delivered one agent's first batch 1.95 s after its
# clock stamp while the others' latest had come 0.4-0.7 s after theirs; its next two came
# 1.79 and 0.93 s after. On the first, the run ended naming a clock drift of +1.28 s.
SKEW_JUDGED_AFTER = 3
_LOG_GROWTH = math.log(GROWTH)


def _bucket(x: float) -> int:
    """0 for |x| < FLOOR_S; else +-(1 + the log-bucket of |x|), the sign of x."""
    a = abs(x)
    if a < FLOOR_S:
        return 0
    b = 1 + int(math.log(a / FLOOR_S) / _LOG_GROWTH)
    return b if x > 0 else -b


def _value(bucket: int) -> float:
    """A bucket's representative value (its geometric middle)."""
    if bucket == 0:
        return 0.0
    a = FLOOR_S * GROWTH ** (abs(bucket) - 0.5)
    return a if bucket > 0 else -a


def _buckets(xs: np.ndarray) -> np.ndarray:
    """``_bucket`` of each of ``xs`` (int64), in numpy."""
    a = np.abs(xs)
    tiny = a < FLOOR_S
    b = 1 + (np.log(np.where(tiny, FLOOR_S, a) / FLOOR_S) / _LOG_GROWTH).astype(np.int64)
    return np.where(tiny, 0, np.where(xs > 0, b, -b))


class HistogramPool:
    """Histograms whose buckets are filled together, when one of them is read.

    The supervisor takes one batch of 100 lags per agent per simulated second. Bucketed
    batch by batch (``add_many`` alone) that was about 15 numpy calls per batch, 118 us on
    this machine and 10 % of the supervisor's samples at N = 128 (py-spy, 2026-12-25);
    pooled, every batch that came since the last read is bucketed in one pass (the live
    view reads each agent's p99 once a second)."""

    def __init__(self) -> None:
        self._pending: list[tuple[Histogram, np.ndarray]] = []
        self._values = 0

    def defer(self, histogram: Histogram, xs: np.ndarray) -> None:
        self._pending.append((histogram, xs))
        self._values += len(xs)
        if self._values >= POOL_VALUES:  # bounded, however long nobody reads
            self.settle()

    def settle(self) -> None:
        """Every pending value into its histogram's buckets."""
        if not self._pending:
            return
        owners, arrays = zip(*self._pending, strict=True)
        self._pending, self._values = [], 0
        xs = np.concatenate(arrays)
        sizes = [len(x) for x in arrays]
        starts = np.cumsum([0, *sizes[:-1]])
        # Each batch's own sum (numpy's order within it, as add_many alone), min and max.
        totals = np.add.reduceat(xs, starts).tolist()
        lows = np.minimum.reduceat(xs, starts).tolist()
        highs = np.maximum.reduceat(xs, starts).tolist()
        for h, total, lo, hi in zip(owners, totals, lows, highs, strict=True):
            h.total += total
            h.min = min(h.min, lo)
            h.max = max(h.max, hi)
        b = _buckets(xs)
        low = int(b.min())
        width = int(b.max()) - low + 1
        which = np.repeat(np.arange(len(arrays)), sizes)
        keys, seen = np.unique(which * width + (b - low), return_counts=True)
        whose, bucket = np.divmod(keys, width)
        for o, k, n in zip(whose.tolist(), (bucket + low).tolist(), seen.tolist(), strict=True):
            counts = owners[o].counts
            counts[k] = counts.get(k, 0) + n


POOL_VALUES = 1 << 16  # pending values at most (512 KiB of float64)


@dataclass
class Histogram:
    """Signed values in log buckets, with exact count, sum, minimum and maximum.

    ``pool``: a shared :class:`HistogramPool` takes ``add_many``'s values into the
    buckets, sum, minimum and maximum later, in one pass with the others' (``count`` and
    ``last`` are current at once); read those through :meth:`quantile`, :meth:`summary`
    or :func:`merge`, which settle the pool first."""

    counts: dict[int, int] = field(default_factory=dict)
    count: int = 0
    total: float = 0.0
    min: float = math.inf
    max: float = -math.inf
    last: float = math.nan
    pool: HistogramPool | None = field(default=None, repr=False, compare=False)
    _keys: list[int] = field(default_factory=list, repr=False, compare=False)  # sorted

    def add(self, x: float) -> None:
        b = _bucket(x)
        self.counts[b] = self.counts.get(b, 0) + 1
        self.count += 1
        self.total += x
        self.last = x
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x

    def add_many(self, xs: np.ndarray) -> None:
        """``add`` for each of ``xs`` in turn, in numpy (the total summed in numpy's order):
        a realtime batch's 100 lags took 247 us as 100 ``add`` calls and take 128 us so
        (this machine, 2026-12-24), once per agent per simulated second; fewer with a
        ``pool``."""
        if not len(xs):
            return
        self.count += len(xs)
        self.last = float(xs[-1])
        if self.pool is not None:
            self.pool.defer(self, xs)
            return
        b = _buckets(xs)
        low = int(b.min())
        seen = np.bincount(b - low)
        counts = self.counts
        for k in np.flatnonzero(seen).tolist():
            counts[k + low] = counts.get(k + low, 0) + int(seen[k])
        self.total += float(xs.sum())
        self.min = min(self.min, float(xs.min()))
        self.max = max(self.max, float(xs.max()))

    def settle(self) -> None:
        """The buckets complete (the pool's pending values in)."""
        if self.pool is not None:
            self.pool.settle()

    def quantile(self, q: float) -> float | None:
        """The ``q``-quantile (0..1) within the bucket width; the exact ends at 0 and 1."""
        if not self.count:
            return None
        self.settle()
        if q <= 0:
            return self.min
        if q >= 1:
            return self.max
        rank = q * (self.count - 1)
        counts = self.counts
        if len(self._keys) != len(counts):  # buckets are only ever added
            self._keys = sorted(counts)
        # The first bucket whose count with all below it exceeds the rank. The live view
        # asks each agent's p99 every second, of some 350 buckets between 10 us and 10 ms:
        # from the top that is a few of them.
        if q > 0.5:
            above = 0
            for b in reversed(self._keys):
                c = counts[b]
                if self.count - above - c <= rank:  # all below b: not past the rank
                    return min(max(_value(b), self.min), self.max)
                above += c
        else:
            seen = 0
            for b in self._keys:
                seen += counts[b]
                if seen > rank:
                    return min(max(_value(b), self.min), self.max)
        return self.max

    def summary(self) -> dict[str, float | int | None] | None:
        """``{p50, p99, max, min, mean, count}`` (seconds), or None when empty."""
        if not self.count:
            return None
        self.settle()
        return {
            "p50": self.quantile(0.5),
            "p99": self.quantile(0.99),
            "max": self.max,
            "min": self.min,
            "mean": self.total / self.count,
            "count": self.count,
        }


def merge(histograms: Iterable[Histogram]) -> Histogram:
    """One histogram of all the values of ``histograms`` (the run's, from the agents')."""
    out = Histogram()
    for h in histograms:
        h.settle()
        for b, c in h.counts.items():
            out.counts[b] = out.counts.get(b, 0) + c
        out.count += h.count
        out.total += h.total
        out.min = min(out.min, h.min)
        out.max = max(out.max, h.max)
    return out


def quantiles(histogram: Histogram) -> dict[str, float | int | None] | None:
    """The three figures the run's record quotes: ``{p50, p99, max}``."""
    s = histogram.summary()
    return None if s is None else {k: s[k] for k in ("p50", "p99", "max")}


@dataclass
class SkewEstimator:
    """Min over the last ``window`` batches of (supervisor clock at receipt - agent clock)."""

    window: int = SKEW_WINDOW
    _recent: deque = field(default_factory=deque)
    estimate: float | None = None  # kept, not recomputed: every batch reads all agents'
    latest: float | None = None  # the newest batch's offset: the supervisor's delay now

    def add(self, offset: float) -> float:
        """One batch's ``receive - agent clock``; returns the current estimate."""
        self.latest = offset
        self._recent.append(offset)
        if len(self._recent) > self.window:
            self._recent.popleft()
        self.estimate = min(self._recent)
        return self.estimate

    @property
    def batches(self) -> int:
        """How many batches the estimate spans (at most ``window``)."""
        return len(self._recent)
