"""``stewart-hil bench`` section "can": the master against six virtual drives on the
virtual bus, on the wall clock. Measures, never asserts.

- the highest cycle rate with zero missed deadlines at it and every rate below it
  (a rate that misses gets a second try): at each rate the master runs its cycle for
  ``_SECONDS`` (six RPDOs, SYNC, six TPDOs, each tick on an absolute
  deadline); a tick is missed when its exchange ends after the next deadline, or a
  TPDO is late (a fault). The virtual bus has no bit rate, so rates above the 70 %
  bus budget are run too (``beyond_bus_budget``) and marked;
- master CPU per tick: CPU time of the master's threads (the cycle and canopen's
  receiver), not of the drives' thread;
- the highest rate at which a ``_NO_STOP_SECONDS`` run ends with no stop, under the
  first wave's rule (a stop at the first SYNC a node leaves unanswered:
  ``tpdo_miss_cycles = 1``) and under the default ride-through policy, in one run;
- lockstep speed: ticks per wall second of ``--clock sim``;
- the worst-case bus load table (computed, see :mod:`hil.canmaster.busload`).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
import uuid
from typing import Any

from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster import busload
from hil.canmaster.backend import CanBackend
from hil.config import Config
from hil.errors import StewartError
from hil.geometry import Platform

RATES_HZ = (100.0, 200.0, 300.0, 400.0, 500.0, 700.0, 1000.0, 1500.0, 2000.0)
_SECONDS = 2.0
_NO_STOP_SECONDS = 10.0
_BITRATES = (125_000, 250_000, 500_000, 1_000_000)
_TABLE_RATES = (50.0, 100.0, 250.0, 480.0, 500.0, 1000.0)


def _setpoint(t: float, base: float = 0.05) -> Setpoint:
    x = base + 0.005 * math.sin(2 * math.pi * 0.5 * t)
    return Setpoint(t, (x,) * 6, (0.0,) * 6, (1500.0,) * 6)


def _thread_cpu(threads: list[threading.Thread]) -> float:
    total = 0.0
    for th in threads:
        if th.ident is None or not th.is_alive():
            continue
        with contextlib.suppress(OSError, AttributeError):  # the thread ended meanwhile
            total += time.clock_gettime(time.pthread_getcpuclockid(th.ident))
    return total


def _master_threads(b: CanBackend) -> list[threading.Thread]:
    names = ("Notifier for bus", "can-master-heartbeat")
    return [th for th in threading.enumerate() if th.name.startswith(names)] if b.network else []


def wall_rate(config: Config, platform: Platform, rate: float, seconds: float = _SECONDS) -> dict[str, Any]:
    b = CanBackend(config, platform, BackendOptions({
        "channel": f"bench-{uuid.uuid4().hex[:8]}", "clock": "wall", "rate_hz": rate,
        "beyond_bus_budget": True, "start_stroke_m": [0.05] * 6}))
    period = 1.0 / rate
    missed = ticks = 0
    fault: str | None = None
    cpu_main = cpu_other = 0.0
    others: list[threading.Thread] = []
    c0 = o0 = 0.0
    try:
        b.connect()
        b.enable()
        others = _master_threads(b)
        c0, o0 = time.thread_time(), _thread_cpu(others)
        start = time.perf_counter()
        n = int(seconds * rate)
        for k in range(n):
            deadline = start + k * period
            while time.perf_counter() < deadline:
                left = deadline - time.perf_counter()
                if left > 0.0005:
                    time.sleep(left - 0.0003)
            b.write(_setpoint(k * period))
            b.read()
            ticks += 1
            if time.perf_counter() > deadline + period:
                missed += 1
    except StewartError as exc:
        fault = str(exc)
        missed += 1
    finally:
        if others:
            cpu_main, cpu_other = time.thread_time() - c0, _thread_cpu(others) - o0
        summary = b.summary()
        b.close()
    return {
        "rate_hz": rate, "ticks": ticks, "missed": missed, "fault": fault,
        "within_bus_budget": busload.budget(rate, config.can.bitrate).ok,
        "master_cpu_per_tick_us": 1e6 * (cpu_main + cpu_other) / ticks if ticks else None,
        "master_cpu_load": (cpu_main + cpu_other) / (ticks * period) if ticks else None,
        "tpdo_wait_max_ms": summary.get("tpdo_wait_max_ms"),
        "tpdo_wait_mean_ms": summary.get("tpdo_wait_mean_ms"),
        "tpdo_missing": summary.get("tpdo_missing"), "tpdo_late": summary.get("tpdo_late"),
    }


def no_stop_rates(config: Config, platform: Platform, seconds: float = _NO_STOP_SECONDS) -> dict[str, Any]:
    """Up the rates until a run of ``seconds`` stops, under each policy (same run, same host)."""
    # The first wave stopped at the first late TPDO too; here a late one is data under both.
    policies = {"first_wave_stop_at_first_miss": config.replace("can", tpdo_miss_cycles=1),
                "ride_through_default": config}
    out: dict[str, Any] = {"seconds": seconds}
    for name, cfg in policies.items():
        runs, best = [], None
        for rate in RATES_HZ:
            r = wall_rate(cfg, platform, rate, seconds)
            runs.append({k: r[k] for k in ("rate_hz", "ticks", "fault", "tpdo_missing", "tpdo_late",
                                           "within_bus_budget")})
            if r["fault"] is not None:
                break
            best = rate
        out[name] = {"highest_rate_hz": best, "runs": runs}
    return out


def lockstep_speed(config: Config, platform: Platform, rate: float = 50.0, ticks: int = 500) -> float:
    b = CanBackend(config, platform, BackendOptions({
        "channel": f"bench-{uuid.uuid4().hex[:8]}", "clock": "sim", "rate_hz": rate,
        "start_stroke_m": [0.05] * 6}))
    try:
        b.connect()
        b.enable()
        t0 = time.perf_counter()
        for k in range(ticks):
            b.write(_setpoint(k / rate))
            b.read()
        return ticks / (time.perf_counter() - t0)
    finally:
        b.close()


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    out: dict[str, Any] = {}
    table = {f"{br // 1000}k": {f"{r:g}Hz": round(100 * busload.budget(r, br).load, 1) for r in _TABLE_RATES}
             for br in _BITRATES}
    out["bus_load_worst_case_percent"] = table
    out["bus_max_rate_hz_at_70pct"] = {f"{br // 1000}k": round(busload.budget(50.0, br).max_rate_hz, 1)
                                       for br in _BITRATES}
    runs = []
    best: float | None = None
    # Up from the lowest rate; the answer is the last rate before the first that misses
    # on both of two tries (one try may meet a stall of the shared host), so a clean run
    # above a failing rate never counts as sustained.
    for rate in RATES_HZ:
        r = wall_rate(config, platform, rate)
        if r["missed"]:
            r = wall_rate(config, platform, rate) | {"first_try_missed": r["missed"]}
        runs.append(r)
        if r["missed"]:
            break
        best = rate
    out["virtual_bus_rates"] = runs
    out["highest_clean_rate_hz"] = best
    at_best = next((r for r in runs if r["rate_hz"] == best), None)
    if at_best is not None:
        out["master_cpu_per_tick_us_at_highest"] = at_best["master_cpu_per_tick_us"]
    low = runs[0] if runs else None
    if low is not None:
        out["master_cpu_per_tick_us_at_100hz"] = low["master_cpu_per_tick_us"]
    ns = no_stop_rates(config, platform)
    out["no_stop_rate_hz_first_wave"] = ns["first_wave_stop_at_first_miss"]["highest_rate_hz"]
    out["no_stop_rate_hz_ride_through"] = ns["ride_through_default"]["highest_rate_hz"]
    out["no_stop"] = ns
    out["lockstep_ticks_per_s"] = lockstep_speed(config, platform)
    return out
