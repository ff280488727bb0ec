"""Static leg forces and inverse dynamics of the platform.

Statics use virtual work in pose coordinates: the actuator forces f (positive
= pushing the leg longer) satisfy Jᵀ f = ∇V, with J = ∂l/∂pose and V the
potential energy of the top, the payload and both parts of every leg. This
includes the legs' own weight, which a massless-leg Jᵀ·w model misses.

Dynamics add the top's inertia (Newton–Euler about its centre of mass); the
legs' inertia is left out (their weight is not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from hil.kinematics import as_poses, inverse_kinematics, pose_jacobian, twist_jacobian
from hil.platformconfig import ActuatorConfig, PayloadConfig, PlatformSections
from hil.rotation import angular_velocity, rotation_derivatives

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MassModel:
    """Masses the actuators carry: the top with its payload, and the two parts of each leg."""

    top_mass_kg: float
    com_m: Array  # (3,) top+payload centre of mass, platform frame
    inertia_kg_m2: Array  # (3, 3) about that centre of mass, platform frame
    cylinder_mass_kg: float
    cylinder_com_m: float  # from the base joint along the leg
    rod_mass_kg: float
    rod_com_m: float  # from the platform joint along the leg
    gravity_m_s2: float

    @classmethod
    def from_config(cls, config: PlatformSections, platform_radius_m: float | None = None) -> MassModel:
        return cls.from_sections(
            config.payload, config.actuator, platform_radius_m or config.geometry.platform_radius_m
        )

    @classmethod
    def from_sections(cls, pay: PayloadConfig, act: ActuatorConfig, radius_m: float) -> MassModel:
        m_top, m_load = pay.platform_mass_kg, pay.payload_mass_kg
        off = np.asarray(pay.com_offset_m, dtype=np.float64)
        total = m_top + m_load
        com = off * m_load / total
        # The top as a uniform disc in its anchor plane; the payload as a point mass.
        disc = np.diag([m_top * radius_m**2 / 4, m_top * radius_m**2 / 4, m_top * radius_m**2 / 2])
        d_top = -com
        d_load = off - com
        inertia = (
            disc
            + m_top * (d_top @ d_top * np.eye(3) - np.outer(d_top, d_top))
            + m_load * (d_load @ d_load * np.eye(3) - np.outer(d_load, d_load))
        )
        return cls(
            total, com, inertia, act.cylinder_mass_kg, act.cylinder_com_m,
            act.rod_mass_kg, act.rod_com_m, pay.gravity_m_s2,
        )


def potential_gradient(platform: Platform, mass: MassModel, poses: object) -> Array:
    """∂V/∂pose (N, 6) for gravity acting on the top and the legs."""
    q = as_poses(poses)
    n = q.shape[0]
    g = mass.gravity_m_s2
    r, dr = rotation_derivatives(q[:, 3:], platform.euler)
    grad = np.zeros((n, 6))
    # Top: height = z + (R c)_z.
    grad[:, 2] += mass.top_mass_kg * g
    grad[:, 3:] += mass.top_mass_kg * g * np.einsum("nja,j->na", dr[:, 2], mass.com_m)
    if mass.cylinder_mass_kg == 0 and mass.rod_mass_kg == 0:
        return grad
    p = q[:, :3].copy()
    p[:, 2] += platform.home_height_m
    legs = p[:, None, :] + np.einsum("nij,kj->nki", r, platform.plat) - platform.base[None]
    length = np.linalg.norm(legs, axis=2)  # (N, 6)
    # dL/dq for the z component of every leg vector, and dl/dq.
    dlegs = np.zeros((n, 6, 3, 6))
    dlegs[:, :, 0, 0] = 1.0
    dlegs[:, :, 1, 1] = 1.0
    dlegs[:, :, 2, 2] = 1.0
    dlegs[:, :, :, 3:] = np.einsum("nija,kj->nkia", dr, platform.plat)
    u = legs / length[..., None]
    dlen = np.einsum("nki,nkia->nka", u, dlegs)  # (N, 6, 6)
    dlz = dlegs[:, :, 2, :]  # (N, 6, 6)
    lz = legs[:, :, 2]
    # d(L_z / l)/dq: how the leg's vertical direction cosine changes.
    ducz = dlz / length[..., None] - (lz / length**2)[..., None] * dlen
    # Cylinder: height = B_z + c1·L_z/l.  Rod: height = B_z + L_z − c2·L_z/l.
    grad += g * mass.cylinder_mass_kg * mass.cylinder_com_m * ducz.sum(axis=1)
    grad += g * mass.rod_mass_kg * (dlz - mass.rod_com_m * ducz).sum(axis=1)
    return grad


def static_leg_forces(platform: Platform, mass: MassModel, poses: object) -> Array:
    """(N, 6) actuator forces (N, + pushes) holding each pose at rest."""
    _, jac = pose_jacobian(platform, poses)
    grad = potential_gradient(platform, mass, poses)
    out = np.linalg.solve(np.transpose(jac, (0, 2, 1)), grad[..., None])[..., 0]
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True)
class DynamicsResult:
    forces_n: Array  # (N, 6)
    leg_speed_m_s: Array  # (N, 6)
    power_w: Array  # (N, 6) mechanical power per actuator, f·l̇
    peak_force_n: Array  # (6,) max |f|
    peak_power_w: Array  # (6,) max |f·l̇|


def inverse_dynamics(
    platform: Platform, mass: MassModel, poses: object, vels: object, accs: object
) -> DynamicsResult:
    """Actuator forces along a trajectory sampled as pose, pose rate, pose acceleration."""
    q = as_poses(poses)
    qd = as_poses(vels, "velocity")
    qdd = as_poses(accs, "acceleration")
    r, _ = rotation_derivatives(q[:, 3:], platform.euler)
    omega, alpha = angular_velocity(q[:, 3:], qd[:, 3:], platform.euler, qdd[:, 3:])
    c = np.einsum("nij,j->ni", r, mass.com_m)  # base-frame offset of the centre of mass
    a_c = qdd[:, :3] + np.cross(alpha, c) + np.cross(omega, np.cross(omega, c))
    m = mass.top_mass_kg
    inertia_w = np.einsum("nij,jk,nlk->nil", r, mass.inertia_kg_m2, r)
    iw = np.einsum("nij,nj->ni", inertia_w, omega)
    # Wrench the legs must apply to the top at its origin, inertial part only:
    # gravity (top and legs) enters through the potential gradient below.
    force = m * a_c
    moment = np.cross(c, force) + np.einsum("nij,nj->ni", inertia_w, alpha) + np.cross(omega, iw)
    wrench = np.concatenate([force, moment], axis=1)
    jt = twist_jacobian(platform, q)
    f_dyn = np.linalg.solve(np.transpose(jt, (0, 2, 1)), wrench[..., None])[..., 0]
    f = f_dyn + static_leg_forces(platform, mass, q)
    _, jq = pose_jacobian(platform, q)
    ldot = np.einsum("nij,nj->ni", jq, qd)
    power = f * ldot
    return DynamicsResult(f, ldot, power, np.abs(f).max(axis=0), np.abs(power).max(axis=0))


def leg_lengths(platform: Platform, poses: object) -> Array:
    return inverse_kinematics(platform, poses)
