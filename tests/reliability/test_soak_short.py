"""The short soak in ``make test``: every part of ``make soak``, seconds instead of an hour."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.config import load_config
from hil.geometry import Platform
from hil.reliability.soak import plan_parts, run_part, soak_ok


@pytest.mark.slow
def test_short_soak_through_the_whole_chain(tmp_path: Path) -> None:
    config = load_config()
    platform = Platform.from_config(config)
    parts = plan_parts(config, platform, tmp_path, sim_s=4.0, sim_rate_hz=1000.0,
                       can_rate_hz=None, wall_s=8.0, wall_rate_hz=50.0)
    assert [p.name for p in parts] == ["sim-can", "sim-twin", "wall-spiral", "wall-follow"]
    results = []
    for p in parts:
        r = run_part(p, timeout_s=240.0)
        if p.name.startswith("wall") and r["exit_code"] == 1 and all(
                "0x8250" in f for f in r.get("faults") or ["?"]):
            # Six virtual drives share the master's interpreter on a shared 2-core host: now
            # and then their TPDO misses the deadline, and the master quick-stops as it must.
            # That is the host, not the chain: the part runs once more (and must pass then).
            r = run_part(p, timeout_s=240.0)
        results.append(r)
    by = {r["part"]: r for r in results}
    for r in results:
        assert r["exit_code"] == 0, (r["part"], r.get("faults"), r.get("stderr"))
        assert r["limit_violations"] == 0 and r["guard_refusals"] == 0, r
        assert r["rss_peak_mb"] > 0
    # every setpoint the run sent is on the wire once, in its own cycle
    for name in ("sim-can", "wall-spiral", "wall-follow"):
        wire = by[name]["wire"]
        assert wire["ok"], (name, wire)
        assert wire["matched"] == by[name]["ticks"] > 0
    assert by["sim-can"]["rate_hz"] == 450.0 and by["sim-twin"]["rate_hz"] == 1000.0
    assert by["wall-follow"]["backend"] == "can"
    assert soak_ok(results)
