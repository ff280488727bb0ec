"""The sim bench section measures real-time factors (it never asserts speed)."""

from __future__ import annotations

import math

from hil.config import Config
from hil.geometry import Platform
from lab.bench.twin import BENCH_RATES_HZ, run_bench


def test_bench_reports_rtf_per_physics_rate(config: Config, platform: Platform) -> None:
    out = run_bench(config, platform, duration_s=1.0)
    for hz in BENCH_RATES_HZ:
        tag = f"{hz:g}hz"
        rtf = out[f"rtf_{tag}"]
        assert math.isfinite(rtf) and rtf > 0
        assert out[f"physics_only_rtf_{tag}"] >= rtf  # the tick loop only adds work
        assert out[f"max_gap_mm_{tag}"] < 0.01
    assert set(out) >= {"rtf_240hz", "rtf_1000hz"}
