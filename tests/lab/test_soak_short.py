"""The short soak in ``make test``: every part of ``make soak``, seconds instead of an hour."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.config import load_config
from hil.geometry import Platform
from hil.testing import netns
from lab.soak import report as soakreport
from lab.soak.run import drives_ended_well, part_timeout_s, plan_parts, run_part, soak_ok
from lab.soak.wall import run_wall_part


@pytest.mark.slow
def test_short_soak_through_the_whole_chain(tmp_path: Path) -> None:
    config = load_config()
    platform = Platform.from_config(config)
    parts = plan_parts(config, platform, tmp_path, sim_s=4.0, sim_rate_hz=1000.0,
                       can_rate_hz=None, wall_s=8.0, wall_rate_hz=50.0, hour_s=5.0)
    assert [p.name for p in parts] == ["sim-can", "sim-twin", "wall-spiral", "wall-follow",
                                       "wall-follow-hour"]
    # As make soak runs them: a wall-clock part stopped by a host stall (the probe saw it) counts
    # as the stop it is, and its time left is run again (here too short to bother).
    results = [run_wall_part(p, 240.0) if p.remake is not None else run_part(p, 240.0) for p in parts]
    by = {r["part"]: r for r in results}
    for r in results:
        assert r["exit_code"] == 0, (r["part"], r.get("faults"), r.get("stderr"))
        assert r["limit_violations"] == 0 and r["guard_refusals"] == 0, r
        assert r["rss_peak_mb"] > 0
    # every setpoint the run sent is on the wire once, in its own cycle
    for name in ("sim-can", "wall-spiral", "wall-follow", "wall-follow-hour"):
        wire = by[name]["wire"]
        assert wire["ok"], (name, wire)
        assert wire["matched"] == by[name]["ticks"]
        # Nothing ran only where a host stall stopped a part of seconds before it moved.
        assert by[name]["ticks"] > 0 or by[name].get("host_stops"), by[name]
    assert by["sim-can"]["rate_hz"] == 450.0 and by["sim-twin"]["rate_hz"] == 1000.0
    assert by["wall-follow"]["backend"] == "can"
    # The wall-clock parts' drives and twin ran in a process of their own, as real drives do
    # (where a private network namespace can be made), and ended without a fault.
    for name in ("wall-spiral", "wall-follow", "wall-follow-hour"):
        r = by[name]
        if netns.problem() is None:
            assert r["drives"].startswith("own process"), r["drives"]
            rep = r["drives_report"]
            assert drives_ended_well(rep), rep
            # The report is the last segment's: after a host stop, that of the time left.
            # (host_stops[i] ends segment i, at the time run so far; the last may end one too)
            n = r["segments"]
            last_s = r["duration_s"] - (r["host_stops"][n - 2]["after_s"] if n > 1 else 0.0)
            assert last_s > 0 or r["host_stops"], r
            assert rep["twin"]["time_s"] > 0.5 * last_s, (rep["twin"], last_s)
            assert rep["twin"]["max_constraint_gap_m"] < 1e-4
            assert r["drives_rss_peak_mb"] > 0
            assert r["host"]["worst_ms"] > 0  # the host probe ran beside it
        else:
            assert r["drives"].startswith("in the master's process"), r["drives"]
    assert soak_ok(results)
    # The soak table (docs/results.md) comes from these same results, a row per part, every one passed.
    rows = soakreport.table(results).splitlines()[2:]
    assert [r.split(" | ")[0].lstrip("| ") for r in rows] == [p.name for p in parts]
    assert all(r.split(" | ")[-1].startswith("passed") for r in rows)
    assert f"{by['sim-can']['ticks']}/{by['sim-can']['ticks']} found once, lost 0" in rows[0]


def test_each_part_is_bounded_by_its_own_length(tmp_path: Path) -> None:
    """The hour part was once killed at 900 s: it had the ten-minute parts' bound."""
    config = load_config()
    platform = Platform.from_config(config)
    parts = plan_parts(config, platform, tmp_path, sim_s=100.0, sim_rate_hz=1000.0,
                       can_rate_hz=None, wall_s=600.0, wall_rate_hz=50.0, hour_s=3600.0)
    bounds = {p.name: part_timeout_s(p, 100.0) for p in parts}
    assert bounds == {"sim-can": 600.0, "sim-twin": 600.0, "wall-spiral": 600.0,
                      "wall-follow": 600.0, "wall-follow-hour": 3900.0}
    # the part a host stall cut short runs again with the time left, bounded by that
    again = next(p for p in parts if p.name == "wall-follow-hour").remake
    assert again is not None and part_timeout_s(again(1200.0, 2), 100.0) == 1500.0
