"""The jitter benchmark lays the OS floor's loops out around the node's tick (issue 15): on a VM a
wake-up that comes right after another one is faster, so a floor bunched with itself or next to
the node measures another wake-up than the node's. These check the node's phase estimate from its
stamps and the clock conversion it goes through (rt_floor's own unit test checks the layout)."""

from __future__ import annotations

import sys
import time

import _sil

P = 20_000_000


def _bench():
    sys.path.insert(0, str(_sil.ROOT / "bench"))
    import dds_bench

    return dds_bench


def test_stamp_phase_is_the_ticks_phase_across_the_wrap_and_a_late_tick():
    b = _bench()
    base = 1_765_000_000 * 10**9 + 19_950_000  # the ticks' phase 50 µs before the wrap at 0
    jitter = [30_000, -20_000, 90_000, 0, 10_000, 80_000, -40_000, 60_000]  # crosses 0
    stamps = [base + k * P + jitter[k % len(jitter)] for k in range(40)]
    stamps[-3] += 9_000_000  # one tick 9 ms late
    got = b.stamp_phase(stamps, P)
    off = (got - base + P // 2) % P - P // 2
    assert abs(off) <= 30_000, off  # the median of the phases, not the mean (9 ms late) or 0
    assert abs(got - stamps[-1]) < P  # an instant next to the stamps, not a bare phase


def test_wall_minus_monotonic_maps_a_wall_instant_onto_the_monotonic_clock():
    b = _bench()
    off = b.wall_minus_monotonic_ns()
    m = time.monotonic_ns()
    w = time.time_ns()
    assert abs((w - off) - m) < 2_000_000  # the same instant on both clocks, within 2 ms
