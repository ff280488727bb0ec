"""The ``mavlink`` bench at other tick rates: sample-to-setpoint latency at 50, 100 and
200 Hz, and ``follow --rate 200`` for a minute on ``mirror`` and on ``can``.

Each is a wall-clock session of :mod:`lab.bench.mavlink_session` (the vehicle in its
own process) in which the vehicle sends 50 samples/s at random gaps of 1–1.5
periods (:mod:`lab.bench.mavlink_vehicle`), as a vehicle streaming ATTITUDE at
50 Hz does: every sample waits for the bridge's next tick, whatever its rate. A
latency is a sample's send to the first setpoint computed from it
(:func:`lab.bench.mavlink_stats.end_to_end`); a tick's timing is
:func:`lab.bench.mavlink_stats.tick_timing`, over the measured segment only (after
the cue's fade-in). Measures, never asserts.
"""

from __future__ import annotations

from typing import Any

from hil.config import Config
from hil.errors import InputError, StewartError
from hil.geometry import Platform
from lab.bench.mavlink_session import BACKENDS, TICK_HZ, session
from lab.bench.mavlink_stats import end_to_end, tick_timing
from lab.bench.mavlink_vehicle import Segment

TICK_RATES_HZ = (50.0, 100.0, 200.0)
FOLLOW_HZ = 200.0
FOLLOW_S = 60.0
_VEHICLE_PER_S = 50.0


def latency_row(sess: dict[str, Any], segment: int, label: str) -> dict[str, Any]:
    """One line of the latency table: the random-phase segment ``segment`` of a session."""
    log = sess["log"]
    lo = log["t0"] + log["segment_starts"][segment]
    hi = log["t0"] + log["segment_starts"][segment + 1]
    timing = tick_timing(sess, lo, hi)
    return {"tick_hz": sess["tick_hz"], "backend": sess["backend"], "run": label,
            "seconds": round(hi - lo, 3), "latency_ms": end_to_end(sess, segment),
            **timing, "stopped_by": sess["stopped_by"], "faults": sess["faults"][:3],
            "feed_losses": sess["feed"]["loss_events"]}


def _run(config: Config, platform: Platform, tick_hz: float, backend: str, seconds: float,
         warmup_s: float, seed: int, label: str) -> dict[str, Any]:
    segs = [Segment("warmup", _VEHICLE_PER_S, warmup_s),
            Segment(label, _VEHICLE_PER_S, seconds, random_phase=True)]
    try:
        sess = session(config, platform, segs, seed, tick_hz=tick_hz, backend=backend)
    except StewartError as exc:  # the row says why, the other rows still run
        return {"tick_hz": tick_hz, "backend": backend, "run": label, "error": str(exc)}
    row = latency_row(sess, 1, label)
    # The whole run as the run loop counted it (warm-up included), for the record.
    row["run_loop"] = {"overruns": sess["overruns"], "skipped": sess["skipped"],
                       "late_p99_ms": round(sess["late_p99_ms"], 3),
                       "late_max_ms": round(sess["late_max_ms"], 3)}
    return row


def follow_rates(config: Config, platform: Platform, e2e_50: dict[str, Any] | None, *,
                 tick_rates: tuple[float, ...] = TICK_RATES_HZ, e2e_s: float = 15.0,
                 follow_s: float = FOLLOW_S, backends: tuple[str, ...] = BACKENDS,
                 warmup_s: float = 2.5, seed: int = 20261221) -> dict[str, Any]:
    """The latency table over ``tick_rates`` (mirror; ``e2e_50``: the 50 Hz row the
    input-rate session already measured, or None to measure it here) and the
    ``follow_s`` runs at ``FOLLOW_HZ`` on each of ``backends``, which are also its
    rows at that rate."""
    if not tick_rates or list(tick_rates) != sorted(set(tick_rates)):
        raise InputError(f"bench tick rates {tick_rates!r}: allowed: distinct, rising, at least one")
    bad = [b for b in backends if b not in BACKENDS]
    if bad:
        raise InputError(f"bench backend {bad[0]!r}; allowed: {', '.join(BACKENDS)}")
    runs: list[dict[str, Any]] = []
    for i, b in enumerate(backends):
        runs.append(_run(config, platform, FOLLOW_HZ, b, follow_s, warmup_s, seed + 100 + i,
                         f"follow {follow_s:g} s"))
    table: list[dict[str, Any]] = []
    for i, hz in enumerate(tick_rates):
        if hz == TICK_HZ and e2e_50 is not None:
            table.append(e2e_50)
        elif hz == FOLLOW_HZ and any(r["backend"] == "mirror" for r in runs):
            table.append(next(r for r in runs if r["backend"] == "mirror"))
        else:
            table.append(_run(config, platform, hz, "mirror", e2e_s, warmup_s, seed + i,
                              "end-to-end"))
    table += [r for r in runs if r["backend"] != "mirror"]
    return {"latency_by_tick_rate": table,
            f"follow_{FOLLOW_HZ:g}hz": {r["backend"]: r for r in runs}}
