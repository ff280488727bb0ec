"""One measured run of the CAN master's cycle on the wall clock (:func:`measure`), with its
tick split and CPU per tick; the ``can`` bench section (:mod:`lab.bench.canmaster`) runs
it with the drives in the master's process, the external master
(:mod:`lab.bench.canmaster_external`) with the drives in a process of their own.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from hil.backends.base import Setpoint
from hil.canmaster import busload
from hil.canmaster.backend import CanBackend
from hil.clock import WallClock
from hil.errors import StewartError
from hil.scheduler import Scheduler

CLEAN_SECONDS = 10.0  # a run is clean when it goes this long with no stop and no overrun
SPLIT_KEYS = ("send", "wait", "answer", "handover", "bookkeeping", "decode", "tick")


def setpoint(t: float, base: float = 0.05) -> Setpoint:
    x = base + 0.005 * math.sin(2 * math.pi * 0.5 * t)
    return Setpoint(t, (x,) * 6, (0.0,) * 6, (1500.0,) * 6)


def thread_cpu_s(threads: list[threading.Thread]) -> float:
    total = 0.0
    for th in threads:
        if th.ident is None or not th.is_alive():
            continue
        with contextlib.suppress(OSError, AttributeError):  # the thread ended meanwhile
            total += time.clock_gettime(time.pthread_getcpuclockid(th.ident))
    return total


def master_threads(b: CanBackend) -> list[threading.Thread]:
    """The master's threads besides the caller's: canopen's receiver, the heartbeat."""
    names = ("Notifier for bus", "can-master-heartbeat")
    return [th for th in threading.enumerate() if th.name.startswith(names)] if b.network else []


def percentile(values: list[float], q: float) -> float | None:
    """Nearest rank; None for no values."""
    if not values:
        return None
    ordered = sorted(values)
    return ordered[max(0, math.ceil(q / 100.0 * len(ordered)) - 1)]


def split_summary(samples: dict[str, list[float]]) -> dict[str, dict[str, float | None]]:
    """p50 / p99 (µs) of each part of the tick."""
    return {f"{k}_us": {"p50": _round(percentile(v, 50)), "p99": _round(percentile(v, 99))}
            for k, v in samples.items()}


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 1)


def measure(b: CanBackend, rate: float, seconds: float,
            other_cpu: Callable[[], float] | None = None) -> dict[str, Any]:
    """Run the enabled backend's cycle for ``seconds`` at ``rate`` on the scheduler, as the
    run loop does (write, then read, each tick); the tick split and the CPU per tick.

    ``other_cpu``: CPU seconds so far of something outside this process (the drives')."""
    assert b.cycle is not None
    cycle = b.cycle
    marks = cycle.marks
    sched = Scheduler(WallClock(), rate)
    samples: dict[str, list[float]] = {k: [] for k in SPLIT_KEYS}
    receivers = master_threads(b)
    fault: str | None = None
    ticks = 0
    cpu0, rx0 = time.thread_time(), thread_cpu_s(receivers)
    ext0 = other_cpu() if other_cpu is not None else 0.0
    now_ns = time.perf_counter_ns
    n = int(seconds * rate)
    try:
        while sched.next_index < n:
            tick = sched.wait()
            sp = setpoint(tick.t_s)
            t_a = now_ns()
            b.write(sp)
            b.read(sp.t_s)
            t_b = now_ns()
            ticks += 1
            send, wait = marks.sent - marks.sending, marks.answered - marks.sent
            samples["send"].append(send / 1e3)
            samples["wait"].append(wait / 1e3)
            samples["bookkeeping"].append((t_b - t_a - send - wait) / 1e3)
            samples["decode"].append(marks.decode_ns / 1e3)
            samples["tick"].append((t_b - t_a) / 1e3)
            sync_wall, stamps = cycle.answer_stamps()
            if stamps and math.isfinite(sync_wall):
                answer_us = 1e6 * (max(stamps) - sync_wall)
                samples["answer"].append(answer_us)
                samples["handover"].append(wait / 1e3 - answer_us)
        # The last tick's work ran past the deadline after it: an overrun too.
        if ticks and time.perf_counter() > sched.deadline(sched.next_index):
            sched.overruns += 1
    except StewartError as exc:
        fault = str(exc)
    cpu_main = time.thread_time() - cpu0
    cpu_rx = thread_cpu_s(receivers) - rx0
    cpu_ext = (other_cpu() - ext0) if other_cpu is not None else None
    summary = b.summary()
    per_tick = 1e6 / ticks if ticks else math.nan
    out: dict[str, Any] = {
        "rate_hz": rate, "ticks": ticks, "overruns": sched.overruns, "skipped": sched.skipped,
        "fault": fault, "clean": fault is None and sched.overruns == 0 and ticks > 0,
        "within_bus_budget": busload.budget(rate, b.settings.bitrate).ok,
        "master_cpu_per_tick_us": round((cpu_main + cpu_rx) * per_tick, 1) if ticks else None,
        "master_receiver_cpu_per_tick_us": round(cpu_rx * per_tick, 1) if ticks else None,
        "late_max_ms": round(1000.0 * sched.lateness.max_s, 3),
        "tpdo_missing": summary.get("tpdo_missing"), "tpdo_late": summary.get("tpdo_late"),
        "tpdo_wait_ran_out_on_time": summary.get("tpdo_wait_ran_out_on_time"),
        "split": split_summary(samples),
    }
    if cpu_ext is not None:
        out["drives_cpu_per_tick_us"] = round(cpu_ext * per_tick, 1) if ticks else None
    return out
