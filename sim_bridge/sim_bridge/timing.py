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
        keep: int = 1_000_000,
    ) -> None:
        if period_s <= 0.0:
            raise ValueError("period must be > 0")
        self.period = period_s
        self.max_lag = max_lag_s
        self.clock = clock
        self.sleep = sleep
        self._keep = keep
        self._lateness: list[float] = []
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
        if len(self._lateness) < self._keep:
            self._lateness.append(lag)
        return lag

    def summary(self) -> PacerStats:
        if self._lateness:
            a = np.asarray(self._lateness) * 1e3
            self.stats.lateness_p50_ms = float(np.percentile(a, 50))
            self.stats.lateness_p99_ms = float(np.percentile(a, 99))
            self.stats.lateness_max_ms = float(a.max())
        return self.stats
