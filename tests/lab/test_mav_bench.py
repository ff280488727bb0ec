"""The ``mavlink`` bench section with tiny parameters: its figures' shape and sanity.

Real UDP on 127.0.0.1, the real feed, cue, follower, run loop and mirror
backend, the vehicle in its own process. Nothing here asserts a time.
"""

from __future__ import annotations

import itertools
import math
import socket
from typing import Any

import pytest
from pymavlink.dialects.v20 import all as mavlink2

from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform
from hil.mavlink.decode import decode
from hil.mavlink.sender import MotionSender
from lab.bench import mavlink as bench
from lab.bench.mavlink_stats import input_rate
from lab.bench.mavlink_vehicle import (
    MAX_TAGS,
    RANDOM_GAP_PERIODS,
    Segment,
    pack_sample,
    schedule,
    yaw_tag,
)


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _finite_stats(s: dict[str, Any]) -> None:
    assert s["n"] > 0
    for key in ("p50", "p99", "max"):
        assert math.isfinite(s[key]) and s[key] > 0, (key, s)
    assert s["p50"] <= s["p99"] <= s["max"]


@pytest.mark.parametrize("tag", [0, 1, 4321, MAX_TAGS - 1])
def test_tag_survives_the_wire(tag: int) -> None:
    """The tag in yaw and time_boot_ms comes back out of the feed's own decoder (float32)."""
    with MotionSender(f"udpout:127.0.0.1:{_port()}") as sender:
        datagram = pack_sample(sender, tag, 12.34)
    parser = mavlink2.MAVLink(None, 250, 191)
    msgs = parser.parse_buffer(bytearray(datagram))
    assert [m.get_type() for m in msgs] == ["HIGHRES_IMU", "ATTITUDE"]
    reading = decode(msgs[1])
    assert reading is not None and not hasattr(reading, "reason")
    assert reading.attitude_rad is not None
    assert yaw_tag(reading.attitude_rad[2]) == tag
    assert msgs[1].time_boot_ms == tag


def test_schedule_rates_and_random_phase() -> None:
    steady, jittered = Segment("a", 200.0, 0.5), Segment("b", 50.0, 2.0, random_phase=True)
    offsets, owner, starts = schedule([steady, jittered], seed=3)
    assert starts == [0.0, 0.5, 2.5]
    assert offsets == sorted(offsets)
    assert owner.count(0) == 100
    jit = [t for t, k in zip(offsets, owner, strict=True) if k == 1]
    gaps = [b - a for a, b in itertools.pairwise(jit)]
    lo, hi = (g / 50.0 for g in RANDOM_GAP_PERIODS)
    assert gaps and all(lo - 1e-12 <= g <= hi + 1e-12 for g in gaps)
    assert max(gaps) - min(gaps) > 0.002  # the phase really moves


def test_bad_parameters_are_refused(config: Config, platform: Platform) -> None:
    with pytest.raises(InputError, match=r"rate 0\.0/s; allowed"):
        Segment("x", 0.0, 1.0)
    with pytest.raises(InputError, match="duration"):
        Segment("x", 10.0, math.inf)
    with pytest.raises(InputError, match="rising"):
        bench.rate_ladder(config, platform, (200.0, 50.0))


def _session(rate: float, seconds: float, use: str) -> dict[str, Any]:
    """A made-up session: samples sent on time at ``rate``; 50 Hz ticks (poll 1 ms late,
    write 0.5 ms later) that use the newest sample (``newest``), one a tick behind
    (``behind``), or lose a third of them (``lossy``: the feed accepted fewer)."""
    n = int(rate * seconds)
    start = [k / rate for k in range(n)]
    polls, ticks, clock = [], [], []
    for i in range(1, int(seconds * 50.0) + 3):  # the bridge ticks on a little past the end
        due = i / 50.0
        poll = due + 0.001
        newest = max(k for k in range(n) if start[k] + 1e-5 < poll)
        tag = newest if use != "behind" else max(newest - int(rate / 50.0), 0)
        accepted = tag + 1 if use != "lossy" else (2 * (tag + 1)) // 3
        polls.append((poll, poll + 1e-4, tag, accepted))
        ticks.append((len(polls) - 1, poll + 0.0005))
        clock.append([due, due + 1e-5, due + 0.002])
    log = {"t0": 0.0, "offsets": start, "owner": [0] * n, "segment_starts": [0.0, seconds],
           "start": start, "done": [t + 1e-5 for t in start]}
    return {"log": log, "polls": polls, "ticks": ticks, "clock": clock}


@pytest.mark.parametrize("use", ["newest", "behind", "lossy"])
def test_backlog_rules(use: str) -> None:
    """The rules see a tick that used an older sample, and samples the feed never got."""
    seg = Segment("r", 500.0, 1.0)
    row = input_rate(_session(seg.rate_per_s, seg.duration_s, use), [seg], 0, 50.0)
    assert row["sent"] == 500 and row["overruns"] == 0 and row["ran_through"]
    if use == "behind":
        assert row["backlog_ticks"] == row["ticks"] > 0 and row["stale_ticks"] > 0
        assert not row["no_backlog"]
    else:
        assert row["backlog_ticks"] == row["stale_ticks"] == 0 and row["no_backlog"]
        assert row["age_ms"]["max"] < 1000.0 / seg.rate_per_s + 1.0
    if use == "behind":
        assert row["received"] is None  # no poll got as far as the last sample
    else:
        lost = 500 - row["received"]
        assert (lost > 100) if use == "lossy" else (lost == 0)


def test_section_figures(config: Config, platform: Platform) -> None:
    rates = (50.0, 1000.0)
    out = bench.run_bench(config, platform, processing_ticks=40, e2e_s=0.8, rates=rates,
                          rate_s=0.4, warmup_s=0.3, attempts=1, tick_rates=(50.0, 100.0, 200.0),
                          follow_s=0.8, follow_backends=("mirror", "can"))
    assert out["tick_hz"] == 50.0
    # Processing: every tick found the sample sent right before it, by its tag.
    _finite_stats(out["processing_us"])
    matched, sent = (int(v) for v in out["processing_matched"].split("/"))
    assert sent == 40 and matched > 0
    _finite_stats(out["processing_feed_poll_us"])
    _finite_stats(out["processing_cue_to_setpoint_us"])
    # The tick's work holds the follower's share; less it, still something.
    _finite_stats(out["processing_tick_us"])
    _finite_stats(out["processing_tick_less_follower_us"])
    assert out["processing_tick_less_follower_us"]["p50"] < out["processing_tick_us"]["p50"]
    # Under the flood (40 datagrams a tick) the tick found the newest of its burst, and
    # every other datagram was read and left undecoded or decoded: none went missing.
    flood, fsent = (int(v) for v in out["processing_flood_2000_matched"].split("/"))
    assert fsent == 40 and flood > 0
    _finite_stats(out["processing_flood_2000_us"])
    _finite_stats(out["processing_flood_2000_tick_us"])
    undecoded = out["processing_flood_2000_undecoded"]
    assert undecoded["superseded"] >= undecoded["over_budget"] >= 0
    # End to end: samples identified at their first setpoint; waiting can only add.
    e2e = out["end_to_end_ms"]
    _finite_stats(e2e)
    assert e2e["n"] + e2e["superseded"] == e2e["sent"]
    assert e2e["p50"] * 1000.0 > out["processing_feed_poll_us"]["p50"]
    rows = out["input_rates"]
    assert [r["rate_per_s"] for r in rows] == list(rates)
    for r in rows:
        assert 0 < r["received"] <= r["sent"]
        assert r["ticks"] > 0
        _finite_stats(r["age_ms"])
        assert r["tick_compute_p99_us"] > 0
        assert r["no_backlog"] == (r["backlog_ticks"] == 0 and r["stale_ticks"] == 0
                                   and r["overruns"] == 0)
        assert r["follower_p99_us"] > 0 and r["tick_less_follower_p99_us"] > 0
    best = out["highest_rate_no_backlog_per_s"]
    assert best is None or best in rates
    if best is not None:
        assert all(r["no_backlog"] for r in rows if r["rate_per_s"] <= best)
    # Tick rates: one latency row per rate on mirror, then the 200 Hz run on can; each
    # sample waits for a tick, so a faster tick can only shorten the wait.
    table = out["latency_by_tick_rate"]
    assert [(r["tick_hz"], r["backend"]) for r in table] == [
        (50.0, "mirror"), (100.0, "mirror"), (200.0, "mirror"), (200.0, "can")]
    for r in table:
        assert "error" not in r, r
        assert r["ticks"] > 0 and r["stopped_by"] is None, r
        _finite_stats(r["latency_ms"])
        assert r["latency_ms"]["n"] + r["latency_ms"]["superseded"] == r["latency_ms"]["sent"]
        assert r["overruns"] >= 0 and r["tick_compute_us"]["n"] == r["ticks"]
        assert r["rest_us"]["p50"] <= r["tick_compute_us"]["p50"]
    runs = out["follow_200hz"]
    assert set(runs) == {"mirror", "can"}
    assert all(r["tick_hz"] == 200.0 and r["run"] == "follow 0.8 s" for r in runs.values())


def test_attitude_bench_measures_the_lag_and_the_clips(config: Config, platform: Platform) -> None:
    """The attitude section on short flights: inside the workspace the setpoint follows the
    vehicle's roll and pitch with no lag beyond its tick and within 0.2°; the turns flight
    banks past the workspace and says so in clipped ticks."""
    from lab.bench import attitude as benchattitude

    calm = benchattitude.fly(config, platform, "turbulence", 8.0)
    assert calm["ticks"] == 400 and calm["ticks_compared"] > 200
    assert calm["lag_ms"] <= 20.0 and calm["max_err_deg"] < 0.2, calm
    assert calm["clipped_ticks"] == 0
    # Aligning can only help: the error at the best lag is never above the one at none.
    assert calm["max_err_deg"] <= calm["max_err_deg_no_lag"] + 1e-12
    turns = benchattitude.fly(config, platform, "turns", 40.0)
    assert turns["vehicle_max_tilt_deg"] > 22.0 and turns["clipped_ticks"] > 0, turns


def test_attitude_reproduction_on_feed_sims_circuit(config: Config, platform: Platform) -> None:
    """``--cueing attitude`` on the circuit (standing, take-off roll, rotation to 8° nose up,
    climb, level-off, into the first 25° bank), stepped through follow's cue and follower:
    where the workspace allows, roll and pitch within 0.3° of the vehicle's; the bank past
    the platform's tilt is clipped and counted."""
    from lab.bench import attitude as benchattitude

    r = benchattitude.fly(config, platform, "circuit", 64.0)
    assert r["ticks_compared"] > 2500 and r["lag_ms"] <= 20.0, r
    assert r["max_err_deg"] < 0.3 and r["rms_err_deg"] < 0.15, r
    assert r["vehicle_max_tilt_deg"] > 22.0 and r["clipped_ticks"] > 0, r
