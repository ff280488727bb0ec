import math

import numpy as np
import pytest

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import leg_vectors, twist_jacobian
from hil.rotation import rotation_matrices
from hil.sizing import paper_figures
from hil.statics import MassModel, inverse_dynamics, potential_gradient, static_leg_forces


def _heavy_legs(config: Config) -> Config:
    return config.replace("actuator", cylinder_mass_kg=1.1, rod_mass_kg=0.7,
                          cylinder_com_m=0.09, rod_com_m=0.11)


def _potential(pl: Platform, m: MassModel, q: np.ndarray) -> float:
    """V computed directly from positions, independent of the gradient code."""
    r = rotation_matrices(q[None, 3:], pl.euler)[0]
    origin = q[:3] + np.array([0, 0, pl.home_height_m])
    v = m.top_mass_kg * (origin + r @ m.com_m)[2]
    legs = leg_vectors(pl, q)[0]
    for i in range(6):
        u = legs[i] / np.linalg.norm(legs[i])
        v += m.cylinder_mass_kg * (pl.base[i] + m.cylinder_com_m * u)[2]
        v += m.rod_mass_kg * (pl.base[i] + legs[i] - m.rod_com_m * u)[2]
    return float(v * m.gravity_m_s2)


def test_home_load_matches_closed_form(config: Config, platform: Platform) -> None:
    m = MassModel.from_config(config)
    f = static_leg_forces(platform, m, np.zeros(6))[0]
    legs = leg_vectors(platform, np.zeros(6))[0]
    sin_th = legs[0, 2] / np.linalg.norm(legs[0])
    expect = m.top_mass_kg * config.payload.gravity_m_s2 / (6 * sin_th)
    assert f == pytest.approx([expect] * 6, rel=1e-12)


def test_gradient_matches_finite_differences(config: Config) -> None:
    c = _heavy_legs(config).replace("payload", com_offset_m=(0.02, -0.01, 0.15))
    pl = Platform.from_config(c)
    m = MassModel.from_config(c)
    q = np.array([0.01, -0.02, 0.08, 0.1, -0.12, 0.2])
    eps = 1e-6
    fd = [(_potential(pl, m, q + eps * e) - _potential(pl, m, q - eps * e)) / (2 * eps)
          for e in np.eye(6)]
    assert np.allclose(potential_gradient(pl, m, q)[0], fd, atol=1e-6)


def test_massless_leg_forces_balance_the_weight(config: Config, platform: Platform) -> None:
    c = config.replace("payload", com_offset_m=(0.03, 0.0, 0.1))
    m = MassModel.from_config(c)
    q = np.array([0.02, 0.0, 0.1, 0.05, 0.1, -0.2])
    f = static_leg_forces(platform, m, q)[0]
    wrench = twist_jacobian(platform, q)[0].T @ f  # what the legs apply to the top
    r = rotation_matrices(q[None, 3:], platform.euler)[0]
    weight = np.array([0, 0, -m.top_mass_kg * c.payload.gravity_m_s2])
    assert np.allclose(wrench[:3], -weight, atol=1e-9)
    assert np.allclose(wrench[3:], -np.cross(r @ m.com_m, weight), atol=1e-9)


def test_leg_masses_add_load(config: Config, platform: Platform) -> None:
    light = static_leg_forces(platform, MassModel.from_config(config), platform.neutral_pose)
    heavy = static_leg_forces(platform, MassModel.from_config(_heavy_legs(config)),
                              platform.neutral_pose)
    assert (heavy > light).all()


def test_dynamics_at_rest_is_statics_and_scales_with_lift(config: Config, platform: Platform) -> None:
    m = MassModel.from_config(_heavy_legs(config))
    q = np.array([[0, 0, 0.1, 0.1, 0, 0.2]])
    z = np.zeros((1, 6))
    rest = inverse_dynamics(platform, m, q, z, z)
    assert np.allclose(rest.forces_n, static_leg_forces(platform, m, q))
    assert np.allclose(rest.power_w, 0)
    up = np.array([[0, 0, 2.0, 0, 0, 0]])
    m0 = MassModel.from_config(config)
    lift = inverse_dynamics(platform, m0, [[0, 0, 0.1, 0, 0, 0]], z, up).forces_n
    still = static_leg_forces(platform, m0, [[0, 0, 0.1, 0, 0, 0]])
    assert np.allclose(lift, still * (9.81 + 2.0) / 9.81)


def test_spinning_top_needs_torque(config: Config, platform: Platform) -> None:
    m = MassModel.from_config(config)
    q = np.array([[0, 0, 0.1, 0, 0, 0]])
    acc = np.array([[0, 0, 0, 0, 0, 3.0]])  # yaw acceleration
    res = inverse_dynamics(platform, m, q, np.zeros((1, 6)), acc)
    wrench = twist_jacobian(platform, q)[0].T @ (res.forces_n[0] -
                                                 static_leg_forces(platform, m, q)[0])
    assert wrench[5] == pytest.approx(m.inertia_kg_m2[2, 2] * 3.0, rel=1e-9)


def test_paper_arithmetic_corrected() -> None:
    fig = paper_figures()
    assert fig["torque_60n_nm"] == pytest.approx(60 * 0.005 / (2 * math.pi))
    assert fig["torque_60n_nm"] == pytest.approx(0.0477, abs=1e-4)  # not the paper's 0.024
    assert fig["per_leg_static_n"] == pytest.approx(61.9, abs=0.1)
    assert abs(fig["friction_as_written_n"]) < 1e-12
    assert fig["friction_mu_w_cos_n"] == pytest.approx(58.6, abs=0.1)
