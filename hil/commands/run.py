"""``stewart-hil run``: pre-flight, then a trajectory through the whole chain on a backend."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from hil import realtime
from hil.backends import create_backend
from hil.clock import make_clock
from hil.commands.inputs import config_and_platform, output_dir
from hil.commands.runcli import (
    Progress,
    add_backend_arguments,
    backend_options,
    format_summary,
    raise_if_refused,
    tick_rate,
)
from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner, RunResult
from hil.stopflag import StopFlag, stop_on_signals
from trajectories import library, preflight


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("trajectory", help=f"one of {', '.join(library.NAMES)}, or a sequence .toml")
    p.add_argument("--dof", type=int, choices=[3, 6], default=6, help="3: rotations only")
    p.add_argument("--no-park", action="store_true", help="stay at the trajectory's end pose")
    p.add_argument("--repeat", type=int, default=1, metavar="N", help="run the trajectory N times")
    add_backend_arguments(p)


def run_trajectory(
    name: str,
    config: Config,
    platform: Platform,
    args: argparse.Namespace,
    out_dir: Path | None,
    *,
    label: str | None = None,
) -> RunResult:
    rate = tick_rate(args, config)
    if getattr(args, "repeat", 1) < 1:
        raise InputError(f"--repeat {args.repeat}: must be >= 1")
    scale = getattr(args, "limits_scale", None) or 1.0
    traj = library.build(name, config, platform, dof=args.dof, rate_hz=rate, slowdown=1.0 / scale)
    vmax = config.actuator.max_speed_m_s
    # before anything is even connected
    preflight.require_ok(traj, platform, rate, max_leg_speed_m_s=vmax)

    def source(start: np.ndarray) -> PlannedMotion:
        motion = plan_run(traj, config, platform, start, rate_hz=rate,
                          park=not getattr(args, "no_park", False),
                          repeat=getattr(args, "repeat", 1))
        for ph in motion.phases:
            preflight.require_ok(ph.trajectory, platform, rate, max_leg_speed_m_s=vmax)
        return motion

    rt = realtime.enter(getattr(args, "rt_priority", 0))  # before the backend starts threads
    options = backend_options(args, str(out_dir) if out_dir else None)
    options["rate_hz"] = rate
    backend = create_backend(args.backend, config, platform, options)
    progress = Progress(label or name, getattr(args, "quiet", False))
    flag = StopFlag()

    def annotate(summary: dict[str, Any]) -> None:
        summary["trajectory"] = name
        summary["realtime"] = rt

    with stop_on_signals(flag):
        runner = Runner(config, platform, backend, make_clock(args.clock), source, rate_hz=rate,
                        out_dir=out_dir, stop=flag, progress=progress, clock_name=args.clock,
                        slim_telemetry=getattr(args, "telemetry", "full") == "slim",
                        annotate=annotate)
        result = runner.run()
    progress.done()
    return result


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    out_dir = output_dir(args.out) if args.out else None
    result = run_trajectory(args.trajectory, config, platform, args, out_dir)
    raise_if_refused(result.summary, result.exit_code)
    print(f"{args.trajectory} on {args.backend} ({args.clock} clock):")
    print("\n".join(format_summary(result.summary)))
    if out_dir is not None:
        print(f"wrote {out_dir / 'telemetry.csv'} and {out_dir / 'summary.json'}")
    return result.exit_code
