"""Absolute-deadline pacing and lateness statistics (no DDS, no physics)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class PacerStats:
    ticks: int = 0
    late_ticks: int = 0  # woke more than one period after the deadline
    slips: int = 0  # fell behind by more than max_lag and re-based the schedule
    lateness_p50_ms: float = 0.0
    lateness_p99_ms: float = 0.0
    lateness_max_ms: float = 0.0


class Pacer:
    """Wakes at t0 + k * period (absolute deadlines, so sleep errors never accumulate).

    If the caller falls more than `max_lag_s` behind, the schedule is re-based (counted as a
    slip) instead of sprinting to catch up; the sim then runs slower than real time for that
    moment, which the real-time factor shows.
    """

    def __init__(
        self,
        period_s: float,
        max_lag_s: float = 0.25,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if period_s <= 0.0:
            raise ValueError("period must be > 0")
        self.period = period_s
        self.max_lag = max_lag_s
        self.clock = clock
        self.sleep = sleep
        self._lateness = LatenessHistogram()
        self.stats = PacerStats()
        self.t0 = 0.0
        self.k = 0

    def start(self) -> float:
        self.t0 = self.clock()
        self.k = 0
        return self.t0

    def wait(self) -> float:
        """Sleep until the next deadline; returns how late we woke (s, >= 0 normally)."""
        self.k += 1
        target = self.t0 + self.k * self.period
        now = self.clock()
        if now < target:
            self.sleep(target - now)
            now = self.clock()
        lag = now - target
        self.stats.ticks += 1
        if lag > self.period:
            self.stats.late_ticks += 1
        if lag > self.max_lag:
            self.t0 += lag
            self.stats.slips += 1
        self._lateness.add(lag)
        return lag

    def summary(self) -> PacerStats:
        if self._lateness.n:
            self.stats.lateness_p50_ms = self._lateness.quantile_ms(0.50)
            self.stats.lateness_p99_ms = self._lateness.quantile_ms(0.99)
            self.stats.lateness_max_ms = self._lateness.max_s * 1e3
        return self.stats


class LatenessHistogram:
    """Wake-up lateness in 10 µs bins up to 100 ms (beyond: the last bin; the maximum is kept
    exactly): percentiles over a whole run in constant memory. A list of every sample grew
    ~30 MB an hour in the real-time bridge (four wake-ups a tick)."""

    BIN_S = 10e-6
    BINS = 10_000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, lag_s: float) -> None:
        self.counts[min(max(int(lag_s / self.BIN_S), 0), self.BINS)] += 1
        self.n += 1
        self.max_s = max(self.max_s, lag_s)

    def quantile_ms(self, q: float) -> float:
        """The upper edge of the bin holding quantile q (at most the maximum), in ms."""
        k = int(np.searchsorted(np.cumsum(self.counts), q * self.n, side="left"))
        if k >= self.BINS:  # beyond the bins: the maximum is the one value known there
            return self.max_s * 1e3
        return min((k + 1) * self.BIN_S, self.max_s) * 1e3
