"""Benchmarks of the bridge: chain compute per tick, the highest clean rate, drift vs the paper's loop."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hil.backends import create_backend
from hil.clock import SteppedClock, WallClock
from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import forward_kinematics_result, ik_one
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner
from hil.scheduler import Scheduler
from lab.bench.timing import percentiles_us
from trajectories import library


class _TimedClock(SteppedClock):
    """A stepped clock that records the wall time spent between waits (the tick's work)."""

    def __init__(self) -> None:
        super().__init__()
        self.work_s: list[float] = []
        self._mark: float | None = None

    def sleep_until(self, t_s: float) -> None:
        now = time.perf_counter()
        if self._mark is not None:
            self.work_s.append(now - self._mark)
        super().sleep_until(t_s)
        self._mark = time.perf_counter()


def _source(config: Config, platform: Platform, rate: float, name: str = "spiral") -> Any:
    traj = library.build(name, config, platform, rate_hz=rate)

    def make(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=rate)

    return make


def chain_compute(config: Config, platform: Platform) -> dict[str, float]:
    clock = _TimedClock()
    backend = create_backend("mirror", config, platform)
    Runner(config, platform, backend, clock, _source(config, platform, 50.0), rate_hz=50.0).run()
    return {f"chain_tick_{k}": v for k, v in percentiles_us(clock.work_s[1:]).items()}


def sustained(config: Config, platform: Platform, rate: float, seconds: float) -> dict[str, Any]:
    src = _source(config, platform, rate)
    backend = create_backend("mirror", config, platform)
    deadline = {"t": time.perf_counter() + seconds}
    runner = Runner(config, platform, backend, WallClock(), src, rate_hz=rate)

    def stop_after(_k: int, _t: float) -> None:
        if time.perf_counter() > deadline["t"] and not runner.stop.requested:
            runner.stop.reason = "bench"
            runner.stop.immediate = True

    runner.on_tick = stop_after
    s = runner.run().summary
    return {"rate_hz": rate, "ticks": s["ticks"], "overruns": s["overruns"],
            "late_p99_ms": s["late_p99_ms"]}


def highest_clean_rate(config: Config, platform: Platform, seconds: float,
                       attempts: int = 2) -> dict[str, Any]:
    """Raise the rate until no attempt of ``seconds`` runs without an overrun.

    A shared machine stalls now and then, so each rate gets ``attempts`` tries
    and counts as sustained if one of them had zero overruns.
    """
    tried = []
    best = 0.0
    for rate in (50.0, 100.0, 200.0, 300.0, 500.0, 700.0, 1000.0):
        runs = []
        for _ in range(attempts):
            r = sustained(config, platform, rate, seconds)
            runs.append(r)
            if r["overruns"] == 0:
                break
        tried.extend(runs)
        if runs[-1]["overruns"] == 0:
            best = rate
        else:
            break
    return {"highest_rate_zero_overruns_hz": best, "rate_trials": tried}


def drift(config: Config, platform: Platform, ticks: int = 3000, rate: float = 500.0) -> dict[str, Any]:
    """The paper's ``work; sleep(1/f)`` against absolute deadlines, the same work per tick."""
    def work() -> None:
        legs = ik_one(platform, [0.01, 0.0, 0.1, 0.05, 0.02, 0.1])
        forward_kinematics_result(platform, legs, platform.neutral_pose)

    period = 1.0 / rate
    # Drift = how late tick N starts against t0 + N·period.
    t0 = time.perf_counter()
    for _ in range(ticks):
        work()
        time.sleep(period)
    paper = time.perf_counter() - t0 - ticks * period
    sched = Scheduler(WallClock(), rate)
    for _ in range(ticks):
        sched.wait()
        work()
    last = sched.wait()
    ours = last.late_s
    return {"drift_ticks": ticks, "drift_rate_hz": rate,
            "paper_sleep_loop_drift_ms": paper * 1000, "scheduler_drift_ms": ours * 1000}


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    out: dict[str, Any] = {}
    out.update(chain_compute(config, platform))
    out.update(highest_clean_rate(config, platform, 10.0))
    out.update(drift(config, platform))
    return out
