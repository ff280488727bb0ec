"""The CAN bench's own arithmetic (nearest-rank percentiles, the rate ladder) and its
no-stop climb over both drive policies, on six in-process drives."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hil.config import Config
from hil.geometry import Platform
from lab.bench import canmaster as bench


def test_percentiles_are_nearest_rank() -> None:
    values = [float(v) for v in range(100, 0, -1)]
    assert bench.percentile(values, 50) == 50.0
    assert bench.percentile(values, 99) == 99.0
    assert bench.percentile(values, 100) == 100.0
    assert bench.percentile([7.0], 1) == 7.0
    assert bench.percentile([], 50) is None
    qs = [bench.percentile(values, q) for q in range(1, 101)]
    assert qs == sorted(qs)  # never falls as q rises


def _scripted(results: dict[float, list[bool]]) -> tuple[Callable[[float], dict[str, Any]], list[float]]:
    calls: list[float] = []

    def run(rate: float) -> dict[str, Any]:
        calls.append(rate)
        clean = results[rate].pop(0)
        return {"rate_hz": rate, "clean": clean, "overruns": 0 if clean else 1, "fault": None}
    return run, calls


def test_the_ladder_stops_at_the_first_rate_that_fails_twice() -> None:
    run, calls = _scripted({100.0: [True], 200.0: [False, True], 300.0: [False, False], 400.0: [True]})
    out = bench.ladder(run, (100.0, 200.0, 300.0, 400.0))
    assert out["highest_clean_rate_hz"] == 200.0  # a second clean try counts
    assert calls == [100.0, 200.0, 200.0, 300.0, 300.0]  # a clean first try is not repeated
    assert [r["rate_hz"] for r in out["runs"]] == [100.0, 200.0, 300.0]
    assert out["runs"][1]["first_try"]["overruns"] == 1  # the failed first try is kept


def test_no_clean_rate_at_all() -> None:
    run, _ = _scripted({100.0: [False, False]})
    assert bench.ladder(run, (100.0, 200.0))["highest_clean_rate_hz"] is None


def test_bench_no_stop_rates_runs_both_policies(config: Config, platform: Platform) -> None:
    out = bench.no_stop_rates(config, platform, seconds=0.2)
    for name in ("first_wave_stop_at_first_miss", "ride_through_default"):
        runs = out[name]["runs"]
        assert runs and runs[0]["rate_hz"] == 100.0
        # The climb stops at the first rate that stopped; the answer is the rate below it.
        stopped = [r for r in runs if r["fault"] is not None]
        assert len(stopped) <= 1 and (not stopped or stopped[0] is runs[-1])
        best = out[name]["highest_rate_hz"]
        assert best == (runs[-2]["rate_hz"] if stopped and len(runs) > 1 else
                        None if stopped else runs[-1]["rate_hz"])
