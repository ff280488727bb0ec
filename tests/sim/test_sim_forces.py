"""Forces during motion: the B-spline shaping gives the inverse-dynamics forces; held
50 Hz steps give meaningless ones (and the 250 N limit still holds)."""

from __future__ import annotations

import numpy as np

from hil.config import Config
from hil.geometry import Platform
from hil.statics import inverse_dynamics
from hil.testing.twinruns import drive, rise_then
from sim.urdf import effective_mass_model
from trajectories.library import build


def _force_errors(config: Config, interpolation: str) -> tuple[np.ndarray, np.ndarray]:
    cfg = config.replace("sim", interpolation=interpolation)
    platform = Platform.from_config(cfg)
    traj = build("test1-fit", cfg, platform)
    dur = float(traj.duration_s)

    def sample(t: float) -> list[np.ndarray]:
        return [np.asarray(x, dtype=np.float64) for x in traj.sample(min(max(t, 0.0), dur))]

    pose_fn, start = rise_then(platform, lambda t: sample(t)[0])
    run = drive(cfg, platform, pose_fn, start + dur + 0.5)
    lat = run.latency_s
    sel = np.flatnonzero((run.t_s >= start + lat + 0.1) & (run.t_s <= start + dur))
    states = [sample(run.t_s[i] - start - lat) for i in sel]
    # The default legs are (nearly) massless, which inverse_dynamics' rigid-top
    # model assumes; the twin's small leg floor masses are put in its mass model.
    dyn = inverse_dynamics(platform, effective_mass_model(cfg),
                           np.array([s[0] for s in states]), np.array([s[1] for s in states]),
                           np.array([s[2] for s in states]))
    forces = np.array([run.forces[i] for i in sel], dtype=np.float64)
    return forces, dyn.forces_n


def test_bspline_forces_match_inverse_dynamics(config: Config) -> None:
    forces, model = _force_errors(config, "bspline")
    err = np.abs(forces - model)
    assert np.abs(model).max() > 90.0  # a real dynamic load, not a hold
    assert err.max() < 5.0
    assert np.sqrt((err**2).mean()) < 0.5


def test_held_steps_give_force_spikes_within_the_limit(config: Config) -> None:
    forces, model = _force_errors(config, "hold")
    assert np.abs(forces - model).max() > 100.0
    assert np.abs(forces).max() <= config.actuator.max_force_n * (1 + 1e-9)
