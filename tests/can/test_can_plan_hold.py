"""Planning after enable must not leave the drives unwritten past their RPDO time-out.

The ten-minute wall soak's spiral took longer to plan (its preflight, its model forces)
than the five periods of the drives' RPDO time-out: all six faulted 0x8250 before the
first tick. The run loop now plans in a thread while it writes the start pose."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hil.backends.base import BackendOptions
from hil.canmaster.backend import CanBackend
from hil.clock import WallClock
from hil.config import Config
from hil.errors import EXIT_OK
from hil.geometry import Platform
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner
from trajectories import library

SHORT = """name = "short"
degrees = true

[[segment]]
label = "yaw 5"
rotation = [0.0, 0.0, 5.0]
duration_s = 0.5

[[segment]]
label = "back"
rotation = [0.0, 0.0, 0.0]
duration_s = 0.5
"""

PLAN_S = 0.6  # six times the drives' RPDO time-out at 50 Hz


def test_a_long_plan_after_enable_holds_the_legs(config: Config, platform: Platform, channel: str,
                                                 tmp_path: Path) -> None:
    seq = tmp_path / "short.toml"
    seq.write_text(SHORT)
    traj = library.build(str(seq), config, platform)
    backend = CanBackend(config, platform, BackendOptions({"channel": channel, "clock": "wall",
                                                           "rate_hz": 50.0}))
    assert backend.idle_limit_s() == config.can.rpdo_timeout_periods / 50.0

    def source(start: np.ndarray) -> PlannedMotion:
        # Busy, holding the interpreter as a long preflight does (not a sleep that lets go).
        end = time.perf_counter() + PLAN_S
        while time.perf_counter() < end:
            pass
        return plan_run(traj, config, platform, start, rate_hz=50.0)

    result = Runner(config, platform, backend, WallClock(), source, rate_hz=50.0,
                    clock_name="wall").run()
    s = result.summary
    assert result.exit_code == EXIT_OK, s["faults"]
    assert s["faults"] == [] and s["limit_violations"] == 0
    held = [e for e in s["events"] if e.startswith("planned for")]
    assert len(held) == 1, s["events"]
    # at least most of the plan's periods were written (a busy host may hold a few back)
    cycles = int(held[0].split("(")[1].split()[0])
    assert cycles >= PLAN_S * 50.0 / 2, held
    assert s["backend_summary"]["fault"] is None


def test_lockstep_plans_inline(config: Config, platform: Platform, channel: str) -> None:
    # stepped time waits for the master: nothing to hold, nothing written
    backend = CanBackend(config, platform, BackendOptions({"channel": channel, "clock": "sim"}))
    assert backend.idle_limit_s() is None
