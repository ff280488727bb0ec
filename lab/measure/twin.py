"""Measure the twin's figures for docs/twin.md: ``python -m lab.measure.twin``.

For each of the library's test1-fit, test2 and spiral (preceded by a rise from
home to neutral), run through :class:`SimBackend` tick by tick and print:

* body pose against the command delayed by the shaping latency, and against
  the shaped goals taken through forward kinematics (what the physics was told);
* the largest constraint gap;
* forces at rest against ``static_leg_forces`` (same leg masses);
* forces in motion against ``inverse_dynamics`` (rigid top, leg weight only);
* the real-time factor of the tick loop.
"""

from __future__ import annotations

import argparse
import functools
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from hil.backends.base import BackendOptions, Feedback, Setpoint
from hil.config import Config, load_config
from hil.geometry import Platform
from hil.kinematics import forward_kinematics, ik_one
from hil.statics import inverse_dynamics, static_leg_forces
from hil.testing.twinruns import drive, rise_then, rotation_error_deg, smoothstep, translation_error_m
from sim.backend import SimBackend
from sim.urdf import effective_mass_model
from trajectories.library import build

Array = npt.NDArray[np.float64]
RISE_S = 2.5
TAIL_S = 1.0


def measure_move(config: Config, platform: Platform, name: str) -> dict[str, float]:
    traj = build(name, config, platform)
    dur = float(traj.duration_s)

    def planned(t: float) -> tuple[Array, Array, Array]:
        p, v, a = traj.sample(min(max(t, 0.0), dur))
        return (np.asarray(p, np.float64), np.asarray(v, np.float64),
                np.asarray(a, np.float64))

    pose_fn, start = rise_then(platform, lambda t: planned(t)[0], RISE_S)
    t0 = time.perf_counter()
    run = drive(config, platform, pose_fn, start + dur + TAIL_S)
    wall = time.perf_counter() - t0
    rate = config.scheduler.rate_hz
    lat = run.latency_s
    f = np.array([[math.nan if v is None else v for v in row] for row in run.forces])
    ref = np.array([pose_fn(t - lat) for t in run.t_s])
    fk = np.array([forward_kinematics(platform, platform.home_leg_m + g, guess=p)
                   for g, p in zip(run.goals, run.pose, strict=True)])
    mass = effective_mass_model(config)
    # Rest: the shaped command is still from three periods into a rest.
    t_arr = run.t_s
    rest = np.flatnonzero(((t_arr >= RISE_S + 3 / rate + 0.01) & (t_arr <= start))
                          | (t_arr >= start + dur + 3 / rate + 0.01))
    statics = static_leg_forces(platform, mass, run.pose[rest])
    moving = np.flatnonzero((t_arr >= start + lat + 0.1) & (t_arr <= start + dur))
    st = [planned(t - start - lat) for t in t_arr[moving]]
    dyn = inverse_dynamics(platform, mass, np.array([s[0] for s in st]),
                           np.array([s[1] for s in st]), np.array([s[2] for s in st]))
    dyn_err = np.abs(f[moving] - dyn.forces_n)
    return {
        "pose_vs_delayed_command_mm": float(translation_error_m(run.pose, ref).max() * 1e3),
        "pose_vs_delayed_command_deg": float(rotation_error_deg(platform, run.pose, ref).max()),
        "pose_vs_fk_of_shaped_goals_mm": float(translation_error_m(run.pose, fk).max() * 1e3),
        "pose_vs_fk_of_shaped_goals_deg": float(rotation_error_deg(platform, run.pose, fk).max()),
        "max_constraint_gap_mm": float(run.gap.max()) * 1e3,
        "statics_max_rel_error": float(np.nanmax(np.abs(f[rest] / statics - 1))),
        "dynamics_max_abs_error_n": float(np.nanmax(dyn_err)),
        "dynamics_rms_error_n": float(np.sqrt(np.nanmean(dyn_err**2))),
        "peak_force_model_n": float(np.abs(dyn.forces_n).max()),
        "real_time_factor": float(run.summary["sim_time_s"]) / wall,
    }


def _run_to_neutral(config: Config, platform: Platform,
                    hold_s: float) -> tuple[SimBackend, Feedback]:
    """Rise from home to neutral and hold there.

    Returns the (still open) backend and its reading 1 s into the hold.
    """
    rate = config.scheduler.rate_hz
    home = platform.home_leg_m
    backend = SimBackend(config, platform, BackendOptions())
    backend.connect()
    first = backend.enable()
    for k in range(round((RISE_S + hold_s) * rate) + 1):
        t = k / rate
        pose = platform.neutral_pose * smoothstep(t / RISE_S)
        lengths = ik_one(platform, [float(v) for v in pose])
        backend.write(Setpoint(t, tuple(lengths[i] - float(home[i]) for i in range(6)),
                               (0.0,) * 6, (0.0,) * 6))
        fb = backend.read(t)
        if abs(t - RISE_S - 1.0) < 0.5 / rate:
            first = fb
    return backend, first


def measure_hold(config: Config, platform: Platform, hold_s: float = 60.0) -> dict[str, float]:
    """Drift of pose, gap and forces over a long hold at neutral (from 1 s into it)."""
    t0 = time.perf_counter()
    backend, first = _run_to_neutral(config, platform, hold_s)
    wall = time.perf_counter() - t0
    try:
        last = backend.read(RISE_S + hold_s)
        a = np.array(first.pose)
        b = np.array(last.pose)
        fa = np.array(first.forces_n, dtype=np.float64)
        fb = np.array(last.forces_n, dtype=np.float64)
        summary = backend.summary()
    finally:
        backend.close()
    return {
        "hold_s": hold_s,
        "position_drift_mm": float(np.abs(b[:3] - a[:3]).max() * 1e3),
        "angle_drift_deg": float(np.degrees(np.abs(b[3:] - a[3:]).max())),
        "force_drift_n": float(np.abs(fb - fa).max()),
        "max_constraint_gap_mm": float(summary["max_constraint_gap_m"]) * 1e3,
        "sim_time_s": float(summary["sim_time_s"]),
        "real_time_factor": float(summary["sim_time_s"]) / wall,
    }


def measure_overload(config: Config, platform: Platform, payload_kg: float) -> dict[str, float]:
    """A payload the 250 N actuators cannot lift: how far it sags, what is reported."""
    heavy = config.replace("payload", payload_mass_kg=payload_kg)
    need = static_leg_forces(platform, effective_mass_model(heavy), platform.neutral_pose)[0]
    backend, _ = _run_to_neutral(heavy, platform, 1.0)
    try:
        fb = backend.read(RISE_S + 1.0)
        summary = backend.summary()
    finally:
        backend.close()
    pose = np.array(fb.pose)
    return {
        "payload_kg": payload_kg,
        "static_force_needed_n": float(need.max()),
        "z_reached_mm": float(pose[2] * 1e3),
        "z_commanded_mm": platform.neutral_z_m * 1e3,
        "max_tracking_error_mm": float(max(summary["max_tracking_error_m"])) * 1e3,
        "legs_saturated": float(sum(1 for s in summary["saturation_steps"] if s > 0)),
        "saturated_time_s_min_leg": float(min(summary["saturation_s"])),
        "forces_unknown_legs": float(sum(1 for f in fb.forces_n or () if f is None)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.measure.twin", description=__doc__.splitlines()[0])
    ap.add_argument("--physics-hz", type=float, default=None)
    ap.add_argument("--interpolation", choices=["bspline", "linear", "hold"], default=None)
    ap.add_argument("--cylinder-kg", type=float, default=1.0)
    ap.add_argument("--rod-kg", type=float, default=0.8)
    ap.add_argument("--moves", default="test1-fit,test2,spiral",
                    help="comma-separated library moves ('' for none)")
    ap.add_argument("--hold-s", type=float, default=0.0, help="also a long hold at neutral")
    ap.add_argument("--overload-kg", type=float, default=0.0, help="also an overload payload")
    args = ap.parse_args(argv)
    config = load_config().replace("actuator", cylinder_mass_kg=args.cylinder_kg,
                                   rod_mass_kg=args.rod_kg)
    sim_changes: dict[str, object] = {}
    if args.physics_hz is not None:
        sim_changes["physics_hz"] = args.physics_hz
    if args.interpolation is not None:
        sim_changes["interpolation"] = args.interpolation
    if sim_changes:
        config = config.replace("sim", **sim_changes)
    platform = Platform.from_config(config)
    print(f"physics {config.sim.physics_hz:g} Hz, {config.sim.interpolation}, legs "
          f"{args.cylinder_kg:g} + {args.rod_kg:g} kg")
    fmt: Callable[[float], str] = lambda v: f"{v:.3g}"  # noqa: E731
    runs: list[tuple[str, Callable[[], dict[str, float]]]] = [
        (name, functools.partial(measure_move, config, platform, name))
        for name in args.moves.split(",") if name
    ]
    if args.hold_s > 0:
        runs.append((f"hold {args.hold_s:g} s",
                     functools.partial(measure_hold, config, platform, args.hold_s)))
    if args.overload_kg > 0:
        runs.append((f"overload {args.overload_kg:g} kg",
                     functools.partial(measure_overload, config, platform, args.overload_kg)))
    for title, fn in runs:
        print(title)
        for k, v in fn().items():
            print(f"  {k:34s} {fmt(v)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
