"""Planner limits derived from the actuators, and the leg rates any limits give.

The derivation (docs/planner.md): at the neutral pose, a single pose coordinate
moving at its velocity limit drives its most-loaded leg at ``speed_fraction`` of
the actuator's top speed (l̇ = J q̇, J = ∂l/∂pose). Acceleration and jerk follow
from ramp times: full speed is reached in ``accel_time_s`` and full acceleration
in ``jerk_time_s``. Several coordinates moving at once can add up on one leg,
which is why pre-flight checks the leg speeds as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.geometry import Platform
from hil.kinematics import pose_jacobian
from hil.platformconfig import ActuatorConfig
from trajectories.limits import PlannerConfig

Array = npt.NDArray[np.float64]

COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
SPEED_FRACTION = 0.9
ACCEL_TIME_S = 0.1
JERK_TIME_S = 0.1


@dataclass(frozen=True)
class DerivedLimits:
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
    jerk: tuple[float, ...]
    leg_speed: float
    leg_acceleration: float
    leg_jerk: float

    def as_config(self) -> PlannerConfig:
        v, a, j = self.velocity, self.acceleration, self.jerk
        return PlannerConfig(
            max_linear_velocity_m_s=(v[0], v[1], v[2]),
            max_linear_acceleration_m_s2=(a[0], a[1], a[2]),
            max_linear_jerk_m_s3=(j[0], j[1], j[2]),
            max_angular_velocity_rad_s=(v[3], v[4], v[5]),
            max_angular_acceleration_rad_s2=(a[3], a[4], a[5]),
            max_angular_jerk_rad_s3=(j[3], j[4], j[5]),
            max_leg_speed_m_s=self.leg_speed,
            max_leg_acceleration_m_s2=self.leg_acceleration,
            max_leg_jerk_m_s3=self.leg_jerk,
        )


def leg_gains(platform: Platform, pose: Array | None = None) -> Array:
    """max over legs of |∂l_i/∂q_j| for each pose coordinate j, at ``pose`` (default neutral)."""
    q = platform.neutral_pose if pose is None else pose
    _, jac = pose_jacobian(platform, q)
    out: Array = np.abs(jac[0]).max(axis=0)
    return out


def derive_limits(
    platform: Platform,
    actuator: ActuatorConfig,
    *,
    speed_fraction: float = SPEED_FRACTION,
    accel_time_s: float = ACCEL_TIME_S,
    jerk_time_s: float = JERK_TIME_S,
) -> DerivedLimits:
    gains = leg_gains(platform)
    leg_speed = speed_fraction * actuator.max_speed_m_s
    vel = leg_speed / gains
    acc = vel / accel_time_s
    jerk = acc / jerk_time_s
    return DerivedLimits(
        tuple(float(x) for x in vel),
        tuple(float(x) for x in acc),
        tuple(float(x) for x in jerk),
        leg_speed,
        leg_speed / accel_time_s,
        leg_speed / accel_time_s / jerk_time_s,
    )


@dataclass(frozen=True)
class LegRates:
    """Peak leg rates (over the six legs) of one coordinate at its limits, at the neutral pose."""

    coordinate: str
    limit_velocity: float
    limit_acceleration: float
    limit_jerk: float
    leg_speed_m_s: float
    leg_acceleration_m_s2: float
    leg_jerk_m_s3: float
    leg: int  # 1..6, the most-loaded leg


def leg_rates(platform: Platform, limits: PlannerConfig) -> list[LegRates]:
    """What the configured limits mean at the legs, to first order (J at the neutral pose)."""
    _, jac = pose_jacobian(platform, platform.neutral_pose)
    absj = np.abs(jac[0])
    rows = []
    for j, name in enumerate(COORDINATES):
        g = float(absj[:, j].max())
        rows.append(
            LegRates(
                name,
                limits.max_velocity[j],
                limits.max_acceleration[j],
                limits.max_jerk[j],
                g * limits.max_velocity[j],
                g * limits.max_acceleration[j],
                g * limits.max_jerk[j],
                int(np.argmax(absj[:, j])) + 1,
            )
        )
    return rows


def worst_combined_leg_speed(platform: Platform, limits: PlannerConfig) -> tuple[int, float]:
    """The leg and speed if every coordinate ran at its limit with the worst signs at once."""
    _, jac = pose_jacobian(platform, platform.neutral_pose)
    speeds = np.abs(jac[0]) @ np.asarray(limits.max_velocity)
    leg = int(np.argmax(speeds))
    return leg + 1, float(speeds[leg])
