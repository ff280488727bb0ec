"""The planner's and the legs' bench sections run and measure (short runs)."""

from __future__ import annotations

from hil.config import Config
from hil.geometry import Platform
from lab.bench.legs import run_bench as run_legs_bench
from lab.bench.planner import run_bench


def test_bench_measures(config: Config, platform: Platform) -> None:
    figures = run_bench(config, platform, segments=5, ticks=20)
    side = figures["test2_paper_vs_planner_50hz"]
    paper, ours = side["paper_linear_legs"], side["ruckig_planner"]
    assert paper["peak_leg_jerk_m_s3"] > ours["peak_leg_jerk_m_s3"] > 0
    assert figures["planning_us_per_segment"]["fastest"]["n"] == 5


def test_the_legs_bench_section_measures_all_three_followers(
        config: Config, platform: Platform) -> None:
    figures = run_legs_bench(config, platform, seconds=3.0)
    for name in ("turbulence", "turns"):
        f = figures[name]
        assert f["ticks"] == 150
        for variant in ("pose_limits_only", "brake", "governed"):
            assert sum(f[variant]["modes"].values()) == 150
        assert f["governed"]["ticks_over_leg_limit"] == 0
        assert f["brake"]["ticks_over_leg_limit"] == 0
        assert "govern" not in f["brake"]["modes"]
        assert f["pose_limits_only"]["peak_leg_speed_m_s"] >= f["governed"]["peak_leg_speed_m_s"]
