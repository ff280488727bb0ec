"""``stewart-hil demo``: the main job on the embedded default.

The paper's ``test1-fit``, ``test2`` and ``spiral`` through the full chain on
the best backend this install has (six virtual CiA 402 drives on an
in-process CAN bus with the twin as their plant; else the twin; else the
mirror), plus the paper's literal ``test1`` shown refused by pre-flight.
Each run gets its telemetry, summary, plots, the CAN log (on ``can``) and the
twin's snapshots ``twin_start.png`` / ``twin_end.png`` (wherever the twin runs:
``sim``, or ``can`` with the twin as the drives' plant) in ``--out``; a table
at the end compares them.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from typing import Any

from hil.commands.inputs import config_and_platform, output_dir
from hil.commands.run import run_trajectory
from hil.commands.runcli import add_backend_arguments, tick_rate
from hil.errors import EXIT_OK, WorkspaceError
from hil.plots import plot_run
from trajectories import library, preflight

DEMO_TRAJECTORIES = ("test1-fit", "test2", "spiral")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_backend_arguments(p, default_backend="auto")
    # Lockstep by default: the demo is the same every time and takes seconds; --clock wall
    # runs it in real time, as on hardware.
    p.set_defaults(out="out/demo", clock="sim")
    p.add_argument("--dof", type=int, choices=[3, 6], default=6, help=argparse.SUPPRESS)
    # "auto" picks the best backend present; the choices come from the registry plus auto.
    for action in p._actions:
        if action.dest == "backend":
            action.choices = ["auto", *(action.choices or [])]


def best_backend() -> tuple[str, dict[str, Any]]:
    """The fullest chain this install can run."""
    if importlib.util.find_spec("hil.canmaster.backend") and importlib.util.find_spec("sim.backend"):
        return "can", {"twin": True}
    if importlib.util.find_spec("sim.backend"):
        return "sim", {}
    return "mirror", {}


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    out = output_dir(args.out)
    if args.backend == "auto":
        args.backend, extra = best_backend()
        if extra.get("twin"):
            args.twin = True
    args.snapshot = True  # the twin's pictures in each run's folder (sim, and can + twin)
    print(f"demo: backend {args.backend}{' + twin' if getattr(args, 'twin', False) else ''}, "
          f"{args.clock} clock, output in {out}/")
    rate = tick_rate(args, config)
    try:
        preflight.require_ok(library.build("test1", config, platform, rate_hz=rate), platform, rate,
                             max_leg_speed_m_s=config.actuator.max_speed_m_s)
        print("test1 (literal): passed pre-flight")
    except WorkspaceError as exc:
        print(f"test1 (literal): refused by pre-flight, as it should be: {exc}")
    rows: list[dict[str, Any]] = []
    worst = EXIT_OK
    for name in DEMO_TRAJECTORIES:
        run_dir = out / name
        if args.backend == "can" and not getattr(args, "can_log", None):
            args.can_log = str(run_dir / "can.log")
        result = run_trajectory(name, config, platform, args, run_dir)
        if args.backend == "can":
            args.can_log = None
        plot_run(run_dir)
        s = result.summary
        rows.append(s)
        worst = max(worst, result.exit_code)
        print(f"{name}: exit {result.exit_code}, {s['ticks']} ticks, max error "
              f"{s['max_err_mm']:.3f} mm / {s['max_err_deg']:.3f}°, faults: {len(s['faults'])}")
    print()
    # The error columns are the trajectory's own ("run" phase): the ramp-in from home at top
    # leg speed is the same for every trajectory and would set all their maxima alike.
    head = ("trajectory", "ticks", "duration s", "late p99 ms", "overruns", "run err mm", "run err °",
            "violations", "leg speed m/s", "force N")
    print("  ".join(f"{h:>12}" for h in head))
    for s in rows:
        force = s.get("peak_leg_force_n")
        run = s.get("max_err_by_phase", {}).get("run")
        cells = (s["trajectory"], s["ticks"], f"{s['duration_s']:.2f}", f"{s['late_p99_ms']:.3f}",
                 s["overruns"], "n/a" if run is None else f"{run['mm']:.3f}",
                 "n/a" if run is None else f"{run['deg']:.3f}",
                 s["limit_violations"], f"{s['peak_leg_speed_m_s']:.3f}",
                 "n/a" if force is None else f"{force:.1f}")
        print("  ".join(f"{c!s:>12}" for c in cells))
    (out / "demo.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"\nwrote {out}/demo.json and, per trajectory, telemetry.csv, summary.json and plots")
    return worst
