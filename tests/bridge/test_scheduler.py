import math
import time

import numpy as np
import pytest

from hil.clock import SteppedClock, WallClock
from hil.errors import InputError
from hil.scheduler import LatenessStats, Scheduler


def test_deadlines_exact_over_1e5_ticks() -> None:
    clock = SteppedClock()
    s = Scheduler(clock, 50.0)
    period = 1 / 50.0
    for k in range(100_000):
        tick = s.wait()
        assert tick.index == k
        assert tick.deadline_s == k * period
        assert tick.late_s == 0.0
        clock.advance(0.3 * period)  # work shorter than a period never shifts a deadline
    assert s.overruns == 0 and s.skipped == 0


def test_overrun_skips_ahead_and_recovers() -> None:
    clock = SteppedClock()
    warnings: list[str] = []
    s = Scheduler(clock, 100.0, warn=warnings.append)
    p = 0.01
    ticks = []
    for k in range(200):
        t = s.wait()
        ticks.append(t)
        clock.advance(3.5 * p if k == 50 else 0.1 * p)
    # Tick 50 (due 0.50 s) worked 3.5 periods, to 0.535 s: deadlines 51 and 52 are dropped
    # and 53, the latest one already due, runs 0.5 period late.
    after = ticks[51]
    assert after.index == 53
    assert after.skipped == 2
    assert after.late_s == pytest.approx(0.5 * p, abs=1e-12)
    assert s.overruns == 1 and s.skipped == 2
    # and every later tick is back on its absolute deadline
    for t in ticks[52:]:
        assert t.deadline_s == pytest.approx(t.index * p, abs=1e-12)
        assert t.late_s == 0.0
    assert len(warnings) == 1 and "overrun at tick 53" in warnings[0]


def test_small_overrun_runs_late_without_skipping() -> None:
    clock = SteppedClock()
    s = Scheduler(clock, 50.0)
    s.wait()
    clock.advance(0.025)  # 1.25 periods of work: due tick 1 is 5 ms late, nothing dropped
    t = s.wait()
    assert (t.index, t.skipped) == (1, 0)
    assert t.late_s == pytest.approx(0.005)
    assert s.overruns == 1


def test_skip_count_is_capped() -> None:
    clock = SteppedClock()
    s = Scheduler(clock, 1000.0, max_skip=10)
    s.wait()
    clock.advance(0.1005)  # 100.5 periods
    t = s.wait()
    assert t.skipped == 10 and t.index == 11
    assert t.late_s == pytest.approx(0.1005 - 0.011)


def test_warnings_are_throttled() -> None:
    clock = SteppedClock()
    warnings: list[str] = []
    s = Scheduler(clock, 100.0, warn=warnings.append, warn_interval_s=1.0)
    for _ in range(500):  # every tick overruns for 5 s of clock time
        s.wait()
        clock.advance(0.0105)
    assert s.overruns >= 499
    assert 5 <= len(warnings) <= 6


@pytest.mark.parametrize("rate", [0.0, -5.0, 1001.0, math.nan])
def test_bad_rate_refused(rate: float) -> None:
    with pytest.raises(InputError, match="rate"):
        Scheduler(SteppedClock(), rate)


@pytest.mark.slow
def test_real_5s_at_50hz_records_lateness() -> None:
    s = Scheduler(WallClock(), 50.0)
    t0 = time.perf_counter()
    n = 250
    for _ in range(n):
        s.wait()
        time.sleep(0.002)  # a little work
    elapsed = time.perf_counter() - t0
    summary = s.summary()
    assert s.lateness.count == n
    assert summary["late_max_ms"] >= summary["late_p99_ms"] >= summary["late_p50_ms"] >= 0
    assert elapsed >= (n - 1) * 0.02
    # Deadlines are start + k*period, not a sum of periods: the only error is one rounding
    # at the clock's magnitude (perf_counter counts from boot, so an ulp there can be 1e-12 s),
    # where a running sum would pile up k of them.
    ulp = math.ulp(s.deadline(n))
    for k in range(n):
        assert s.deadline(k) - s.deadline(0) == pytest.approx(k * 0.02, abs=2 * ulp)
    # No drift: lateness does not build up with the work, as after a sleep-after-work loop
    # (which would be 2 ms × k late by tick k: 250 ms on average here).
    assert summary["late_p50_ms"] < 10.0


def test_lateness_percentiles_from_bins_match_exact_ones_within_a_bin() -> None:
    rng = np.random.default_rng(3)
    samples = np.concatenate([np.zeros(500), rng.lognormal(np.log(2e-4), 1.0, 20_000),
                              [0.25]])  # zeros (lockstep), a spread of lateness, one stall
    stats = LatenessStats()
    for v in samples:
        stats.add(float(v))
    assert stats.count == samples.size and stats.max_s == 0.25
    for q in (50, 90, 99, 99.9):
        exact = float(np.percentile(samples, q, method="inverted_cdf"))
        assert exact <= stats.percentile_s(q) <= exact * 10 ** (1 / 100) * (1 + 1e-12), q
    assert stats.percentile_s(100) == 0.25
    assert LatenessStats().summary_ms() == {"late_p50_ms": 0.0, "late_p99_ms": 0.0, "late_max_ms": 0.0}
    zeros = LatenessStats()
    for _ in range(10):
        zeros.add(0.0)
    assert zeros.summary_ms()["late_p99_ms"] == 0.0
    # The memory does not grow with the run.
    assert len(stats.bins) == len(LatenessStats().bins)
