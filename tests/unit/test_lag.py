"""The bounded lag/skew summaries: quantiles within the bucket width, bounded memory."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from etoc_agent.runtime.lag import (
    FLOOR_S,
    GROWTH,
    POOL_VALUES,
    Histogram,
    HistogramPool,
    SkewEstimator,
    _value,
    merge,
    quantiles,
)


def test_quantiles_are_within_the_bucket_width_and_the_ends_exact():
    rng = random.Random(7)
    values = [rng.lognormvariate(-6, 1.5) * rng.choice((1, 1, 1, -1)) for _ in range(20_000)]
    h = Histogram()
    for x in values:
        h.add(x)
    ordered = sorted(values)
    for q in (0.1, 0.5, 0.9, 0.99):
        true = ordered[round(q * (len(ordered) - 1))]
        assert h.quantile(q) == pytest.approx(true, rel=GROWTH - 1 + 1e-3, abs=2e-6)
    s = h.summary()
    assert s["max"] == max(values) and s["min"] == min(values) and s["count"] == len(values)
    assert s["mean"] == pytest.approx(sum(values) / len(values))


def test_memory_does_not_grow_with_the_number_of_ticks():
    """Buckets between 1 us and 50 ms: at most log(5e4) / log(1.02) + 2 of them, whatever
    the count (a list per tick held 200 000 here)."""
    h = Histogram()
    rng = random.Random(1)
    for _ in range(200_000):
        h.add(rng.uniform(0, 0.05))
    assert h.count == 200_000
    assert len(h.counts) <= math.log(0.05 / FLOOR_S) / math.log(GROWTH) + 2


def test_merge_and_empty():
    a, b = Histogram(), Histogram()
    for x in (0.001, 0.002):
        a.add(x)
    b.add(0.5)
    m = merge([a, b, Histogram()])
    assert m.count == 3 and m.max == 0.5 and m.min == 0.001
    assert quantiles(m)["max"] == 0.5
    assert Histogram().summary() is None and quantiles(Histogram()) is None


def test_skew_is_the_minimum_over_the_window():
    s = SkewEstimator(window=3)
    assert s.estimate is None
    assert [s.add(x) for x in (1.8, 0.9, 0.002, 0.5, 0.6, 0.7)] == [
        1.8,
        0.9,
        0.002,
        0.002,
        0.002,
        0.5,
    ]


def test_older_bags_and_lockstep_runs_print_no_realtime_line():
    from etoc_agent.records.inspect import realtime_line, restart_lines

    assert realtime_line(None) is None and restart_lines([]) == []
    line = realtime_line({"lag_s": {"p50": 0.001, "p99": 0.002, "max": 0.01}, "skew_s": None})
    assert line == "realtime: lag_s (ms) p50 1.00 p99 2.00 max 10.00; skew_s (ms) -"
    (text,) = restart_lines([{"agent": 2, "incarnation": 1, "t": 7.2, "checkpoint_tick": None}])
    assert "agent 2 restarted (incarnation 1)" in text and "no checkpoint" in text


def test_add_many_keeps_what_add_one_at_a_time_keeps():
    """Lags of both signs, zero, below the floor, and across many buckets."""
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.normal(0.002, 0.004, 300), [0.0, 5e-7, -5e-7, 12.0, -3.0]])
    one, many = Histogram(), Histogram()
    for x in xs:
        one.add(float(x))
    for part in np.array_split(xs, 7):
        many.add_many(part)
    many.add_many(np.array([]))
    assert many.counts == one.counts and many.count == one.count
    assert (many.min, many.max, many.last) == (one.min, one.max, one.last)
    assert math.isclose(many.total, one.total, rel_tol=1e-12)


def test_pooled_histograms_keep_what_each_keeps_alone():
    """Batches of several agents pooled, read between batches and at the end: each
    histogram's buckets, count and ends are those of its own batches bucketed one by one."""
    rng = np.random.default_rng(5)
    pool = HistogramPool()
    pooled = [Histogram(pool=pool) for _ in range(4)]
    alone = [Histogram() for _ in range(4)]
    for turn in range(30):
        for i in range(4):
            xs = rng.normal(0.001 * (i + 1), 0.003, 100)
            xs[turn % 100] = 0.0 if i == 0 else -4e-7  # below the floor
            pooled[i].add_many(xs)
            alone[i].add_many(xs)
        if turn % 7 == 3:  # a reader in between settles the pool
            assert pooled[2].quantile(0.99) == alone[2].quantile(0.99)
    for p, a in zip(pooled, alone, strict=True):
        assert p.summary() == a.summary() and p.counts == a.counts
        assert (p.count, p.last, p.min, p.max) == (a.count, a.last, a.min, a.max)
    assert merge(pooled).counts == merge(alone).counts


def test_a_pool_nobody_reads_stays_bounded():
    pool = HistogramPool()
    h = Histogram(pool=pool)
    for _ in range(POOL_VALUES // 100 + 1):
        h.add_many(np.full(100, 0.002))
    assert pool._values < POOL_VALUES and sum(h.counts.values()) >= POOL_VALUES


def test_every_quantile_is_the_first_bucket_past_its_rank():
    """From the top (q > 0.5) or the bottom, with buckets added between reads: the bucket
    a plain walk over the sorted buckets finds, for every q in steps of 0.001."""
    rng = np.random.default_rng(11)
    h = Histogram()
    for part in range(3):
        h.add_many(rng.lognormal(-7 + part, 1.0, 500) * rng.choice([1, -1], 500))
        ordered = sorted(h.counts)
        ranks = [i / (h.count - 1) for i in range(0, h.count, 7)]  # ranks on a count
        for q in np.linspace(0.0005, 0.9995, 1000).tolist() + ranks:
            rank, seen = q * (h.count - 1), 0
            for b in ordered:
                seen += h.counts[b]
                if seen > rank:
                    break
            assert h.quantile(q) == min(max(_value(b), h.min), h.max), (part, q)
