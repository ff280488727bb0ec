"""``stewart-hil check TRAJECTORY``: pre-flight a trajectory without moving anything.

Exit 0 with the segments and margins, or 3 with the first violation (time,
leg, limit, value, overshoot). ``--limits`` prints the planner limits and the
leg rates they give instead.
"""

from __future__ import annotations

import argparse

from hil.commands.runcli import tick_rate
from hil.config import load_config
from hil.errors import InputError, WorkspaceError
from hil.geometry import Platform
from trajectories.leg_limits import derive_limits, leg_rates, worst_combined_leg_speed

_UNITS = ("m", "m", "m", "rad", "rad", "rad")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "trajectory", nargs="?", metavar="TRAJECTORY",
        help="test1, test1-fit, test2, spiral, or a sequence .toml file",
    )
    parser.add_argument("--dof", type=int, choices=(3, 6), default=6,
                        help="3: the paper's RPR mode, rotations only (default 6)")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="tick rate (default: [scheduler] rate_hz)")
    parser.add_argument("--limits", action="store_true",
                        help="print the planner limits and the leg rates they give")


def _limits_table(config: object, platform: Platform, rate_hz: float) -> list[str]:
    from trajectories.library import NAMES, build  # lazy: ruckig (the planner)
    from trajectories.preflight import check

    limits = config.planner  # type: ignore[attr-defined]
    actuator = config.actuator  # type: ignore[attr-defined]
    derived = derive_limits(platform, actuator)
    lines = [
        f"planner limits and the leg rates they give at the neutral pose "
        f"(actuator top speed {actuator.max_speed_m_s * 1000:.1f} mm/s)",
        f"{'coord':<6} {'velocity':>12} {'accel':>12} {'jerk':>12} {'derived v':>10}"
        f" {'leg':>4} {'leg speed':>12} {'leg accel':>12} {'leg jerk':>12}",
    ]
    for k, row in enumerate(leg_rates(platform, limits)):
        u = _UNITS[k]
        lines.append(
            f"{row.coordinate:<6} {row.limit_velocity:>8.3f} {u}/s {row.limit_acceleration:>7.2f} "
            f"{u}/s² {row.limit_jerk:>7.1f} {u}/s³ {derived.velocity[k]:>10.4f} {row.leg:>4} "
            f"{row.leg_speed_m_s * 1000:>7.1f} mm/s {row.leg_acceleration_m_s2:>7.3f} m/s² "
            f"{row.leg_jerk_m_s3:>7.2f} m/s³"
        )
    leg, speed = worst_combined_leg_speed(platform, limits)
    lines.append(
        f"all six coordinates at their limits with the worst signs: leg {leg} at "
        f"{speed * 1000:.1f} mm/s (pre-flight checks the real leg speeds)"
    )
    for name in NAMES:
        traj = build(name, config, platform, rate_hz=rate_hz)
        rep = check(traj, platform, rate_hz, max_leg_speed_m_s=actuator.max_speed_m_s)
        lines.append(f"peak leg speed on {name:<10} {rep.peak_leg_speed_m_s * 1000:7.1f} mm/s")
    return lines


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    platform = Platform.from_config(config)
    rate = tick_rate(args, config)
    if args.limits:
        print("\n".join(_limits_table(config, platform, rate)))
        if args.trajectory is None:
            return 0
    if args.trajectory is None:
        raise InputError("give a TRAJECTORY (test1, test1-fit, test2, spiral, or a .toml file)")

    from trajectories.library import build  # lazy: ruckig (the planner)
    from trajectories.preflight import check

    traj = build(args.trajectory, config, platform, dof=args.dof, rate_hz=rate)
    print(f"{traj.name}: {traj.duration_s:.3f} s, {len(traj.segments)} segments, "
          f"checked at {rate:g} Hz")
    for seg in traj.segments:
        asked = "fastest" if seg.requested_s is None else f"{seg.requested_s:g} s"
        line = "" if seg.straight is None else ("  straight" if seg.straight else "  curved")
        print(f"  {seg.start_s:8.3f} – {seg.end_s:8.3f} s  {seg.label:<34} ({seg.kind}, "
              f"asked {asked}){line}")
    report = check(traj, platform, rate, max_leg_speed_m_s=config.actuator.max_speed_m_s)
    print(f"  peak leg speed {report.peak_leg_speed_m_s * 1000:.1f} mm/s "
          f"(actuator {config.actuator.max_speed_m_s * 1000:.1f} mm/s)")
    if not report.ok:
        raise WorkspaceError(report.describe())
    print(report.describe())
    return 0
