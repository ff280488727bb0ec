"""``stewart-hil bench`` section "can": the master's cycle on the wall clock, with the six
virtual drives in the master's process (virtual bus) and in a process of their own
(``stewart-hil servos`` over udp_multicast in a private network namespace), in one run.
Measures, never asserts.

- **highest clean rate**, per place of the drives: a run is *clean* when it goes
  ``CLEAN_SECONDS`` (10 s) on the wall clock, paced by the run loop's own scheduler
  (:class:`hil.scheduler.Scheduler`), with no stop (no fault: the default ride-through
  policy) and no overrun (no tick whose write + read ran past the next deadline).
  Up the rates from the lowest; a rate that is not clean gets a second try (one try may
  meet a stall of the shared host); the figure is the last rate before the first that
  failed both tries. The virtual bus has no bit rate, so rates above the 70 % bus budget
  are run too and marked (``within_bus_budget``);
- **the master's tick split**, p50 / p99 per run: *send* (the six RPDOs and the SYNC
  built and handed to python-can), *wait* (SYNC out to the six TPDOs in, or the wait run
  out), itself split into the drives' *answer* (the last TPDO's receive stamp after the
  SYNC's send time, on the host's clock) and the master's *hand-over* (that stamp to the
  wait's end), *bookkeeping* (the rest of write + read: checks, the watch, ramp, counts,
  feedback) and *decode* (the receiving thread's time in the TPDO callbacks, which runs
  inside the wait). Read from :class:`hil.canmaster.cycle.TickMarks`;
- master CPU per tick: the master's threads (the cycle, canopen's receiver, the
  heartbeat), not the drives'; with external drives also the drives' process's;
- each place of the drives once at 480 Hz (the bus's limit at 1 Mbit/s), clean or not, and
  there cProfile of the master (every thread) and of the drives' process
  (:mod:`lab.bench.canmaster_external`);
- before / after: the baseline (:data:`lab.bench.canmaster_baseline.BASELINE` undone) at this
  code's highest clean rate, beside this code's run there;
- the highest rate at which a 10 s run ends with no stop, in-process, under the first
  wave's rule (``tpdo_miss_cycles = 1``) and the ride-through default;
- lockstep speed, and the worst-case bus load table (computed: :mod:`hil.canmaster.busload`).
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Callable
from typing import Any

from hil.backends.base import BackendOptions
from hil.canmaster import busload
from hil.canmaster.backend import CanBackend
from hil.config import Config
from hil.errors import StewartError
from hil.geometry import Platform
from lab.bench import canmaster_external as benchext
from lab.bench.canmaster_baseline import BASELINE, baseline_drives, baseline_master
from lab.bench.canmaster_measure import CLEAN_SECONDS, measure, setpoint

# The section's figures are named and ranked as one run measures them.
from lab.bench.canmaster_measure import SPLIT_KEYS as SPLIT_KEYS
from lab.bench.canmaster_measure import percentile as percentile

RATES_HZ = (100.0, 200.0, 300.0, 400.0, 450.0, 480.0, 500.0, 600.0, 700.0, 1000.0)
NO_STOP_RATES_HZ = (100.0, 200.0, 300.0, 400.0, 500.0, 700.0, 1000.0)
SPLIT_RATE_HZ = 200.0  # the tick split is also reported here, beside the highest clean rate
# At 1 Mbit/s the bus allows 484.6 Hz within 70 %: each place of the drives is also run (once)
# here, clean or not, and the external drives are profiled here.
BUS_LIMIT_RATE_HZ = 480.0
_BITRATES = (125_000, 250_000, 500_000, 1_000_000)
_TABLE_RATES = (50.0, 100.0, 250.0, 480.0, 500.0, 1000.0)


def in_process_run(config: Config, platform: Platform, rate: float,
                   seconds: float = CLEAN_SECONDS, *, baseline: bool = False) -> dict[str, Any]:
    """One run with the six drives in this process, on the virtual bus (``baseline``: as
    before the changes of :data:`lab.bench.canmaster_baseline.BASELINE`)."""
    b = CanBackend(config, platform, BackendOptions({
        "channel": f"bench-{uuid.uuid4().hex[:8]}", "clock": "wall", "rate_hz": rate,
        "beyond_bus_budget": True, "start_stroke_m": [0.05] * 6}))
    with baseline_drives() if baseline else contextlib.nullcontext():
        try:
            b.connect()
            b.enable()
            if baseline:
                baseline_master(b)
            return measure(b, rate, seconds)
        except StewartError as exc:
            return {"rate_hz": rate, "ticks": 0, "overruns": 0, "fault": f"bring-up: {exc}", "clean": False}
        finally:
            b.close()


def ladder(run: Callable[[float], dict[str, Any]], rates: tuple[float, ...] = RATES_HZ) -> dict[str, Any]:
    """Up the rates until one is not clean on two tries; the highest clean rate before it."""
    runs: list[dict[str, Any]] = []
    best: float | None = None
    for rate in rates:
        r = run(rate)
        if not r["clean"]:
            first = {k: r.get(k) for k in ("overruns", "fault", "tpdo_missing", "tpdo_late")}
            r = run(rate) | {"first_try": first}
        runs.append(r)
        if not r["clean"]:
            break
        best = rate
    return {"highest_clean_rate_hz": best, "runs": runs}


def at_rate(runs: list[dict[str, Any]], rate: float | None) -> dict[str, Any] | None:
    return next((r for r in runs if r["rate_hz"] == rate), None)


def no_stop_rates(config: Config, platform: Platform, seconds: float = CLEAN_SECONDS) -> dict[str, Any]:
    """Up the rates until a run of ``seconds`` stops, under each policy (same run, same host)."""
    # The first wave stopped at the first late TPDO too; here a late one is data under both.
    policies = {"first_wave_stop_at_first_miss": config.replace("can", tpdo_miss_cycles=1),
                "ride_through_default": config}
    out: dict[str, Any] = {"seconds": seconds}
    for name, cfg in policies.items():
        runs, best = [], None
        for rate in NO_STOP_RATES_HZ:
            r = in_process_run(cfg, platform, rate, seconds)
            runs.append({k: r.get(k) for k in ("rate_hz", "ticks", "fault", "tpdo_missing", "tpdo_late",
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
            b.write(setpoint(k / rate))
            b.read(k / rate)
        return ticks / (time.perf_counter() - t0)
    finally:
        b.close()


def _headline(prefix: str, lad: dict[str, Any], out: dict[str, Any]) -> None:
    best = lad["highest_clean_rate_hz"]
    out[f"{prefix}_highest_clean_rate_hz"] = best
    for rate, tag in ((SPLIT_RATE_HZ, f"{SPLIT_RATE_HZ:g}hz"), (best, "highest")):
        r = at_rate(lad["runs"], rate)
        if r is not None and "split" in r:
            out[f"{prefix}_split_at_{tag}"] = {"rate_hz": r["rate_hz"], **r["split"]}
            out[f"{prefix}_master_cpu_per_tick_us_at_{tag}"] = r["master_cpu_per_tick_us"]
            if "drives_cpu_per_tick_us" in r:
                out[f"{prefix}_drives_cpu_per_tick_us_at_{tag}"] = r["drives_cpu_per_tick_us"]


_AB_KEYS = ("rate_hz", "ticks", "overruns", "fault", "tpdo_missing", "tpdo_late",
            "master_cpu_per_tick_us", "drives_cpu_per_tick_us")


def _brief(r: dict[str, Any]) -> dict[str, Any]:
    out = {k: r[k] for k in _AB_KEYS if k in r}
    for part in ("send", "wait", "answer"):
        if "split" in r:
            out[f"{part}_us_p50_p99"] = [r["split"][f"{part}_us"]["p50"], r["split"][f"{part}_us"]["p99"]]
    return out


def before_after(after: dict[str, Any] | None, run_before: Callable[[float], dict[str, Any]],
                 rate: float) -> dict[str, Any]:
    """The baseline at ``rate`` beside this code's run there (the ladder's, same bench run)."""
    return {"before": _brief(run_before(rate)), "after": _brief(after) if after is not None else None}


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    out: dict[str, Any] = {"clean_run_seconds": CLEAN_SECONDS}
    table = {f"{br // 1000}k": {f"{r:g}Hz": round(100 * busload.budget(r, br).load, 1) for r in _TABLE_RATES}
             for br in _BITRATES}
    out["bus_load_worst_case_percent"] = table
    out["bus_max_rate_hz_at_70pct"] = {f"{br // 1000}k": round(busload.budget(50.0, br).max_rate_hz, 1)
                                       for br in _BITRATES}
    inproc = ladder(lambda rate: in_process_run(config, platform, rate))
    _headline("inprocess", inproc, out)
    out["inprocess_at_480hz"] = (at_rate(inproc["runs"], BUS_LIMIT_RATE_HZ)
                                 or in_process_run(config, platform, BUS_LIMIT_RATE_HZ))
    # Before / after: the baseline (BASELINE undone) at this code's highest clean
    # rate, or at the lowest rate tried if none was clean.
    out["baseline_is"] = list(BASELINE)
    ab = inproc["highest_clean_rate_hz"] or RATES_HZ[0]
    out["inprocess_before_after"] = before_after(
        at_rate(inproc["runs"], ab), lambda rate: in_process_run(config, platform, rate, baseline=True), ab)
    why = benchext.problem()
    if why is None:
        ext = ladder(lambda rate: benchext.external_run(config, rate))
        _headline("external", ext, out)
        out["external_at_480hz"] = (at_rate(ext["runs"], BUS_LIMIT_RATE_HZ)
                                    or benchext.external_run(config, BUS_LIMIT_RATE_HZ))
        ab = ext["highest_clean_rate_hz"] or RATES_HZ[0]
        out["external_before_after"] = before_after(
            at_rate(ext["runs"], ab), lambda rate: benchext.external_run(config, rate, baseline=True), ab)
        out["external_profile"] = benchext.external_run(config, BUS_LIMIT_RATE_HZ, profile=True)
        out["external_runs"] = ext["runs"]
    else:
        out["external_skipped"] = why
    out["inprocess_runs"] = inproc["runs"]
    ns = no_stop_rates(config, platform)
    out["no_stop_rate_hz_first_wave"] = ns["first_wave_stop_at_first_miss"]["highest_rate_hz"]
    out["no_stop_rate_hz_ride_through"] = ns["ride_through_default"]["highest_rate_hz"]
    out["no_stop"] = ns
    out["lockstep_ticks_per_s"] = lockstep_speed(config, platform)
    return out
