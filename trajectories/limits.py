"""Planner limits per pose coordinate (x, y, z in m; roll, pitch, yaw in rad).

The defaults are :func:`trajectories.leg_limits.derive_limits` for the shipped
platform (90 % of the actuator's 0.100 m/s on the most-loaded leg at the neutral
pose, full speed in 0.1 s, full acceleration in 0.1 s), rounded down to two
significant figures, and the same leg budget itself for "fastest" moves;
``stewart-hil check --limits`` prints the leg rates they give and
docs/planner.md explains them. Keep hil/default.toml's [planner] in step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import positive

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class PlannerConfig:
    SECTION: ClassVar[str] = "planner"
    max_linear_velocity_m_s: Triple = (0.31, 0.27, 0.095)
    max_linear_acceleration_m_s2: Triple = (3.1, 2.7, 0.95)
    max_linear_jerk_m_s3: Triple = (31.0, 27.0, 9.5)
    max_angular_velocity_rad_s: Triple = (0.48, 0.50, 1.4)
    max_angular_acceleration_rad_s2: Triple = (4.8, 5.0, 14.0)
    max_angular_jerk_rad_s3: Triple = (48.0, 50.0, 140.0)
    # "As fast as the limits allow" also keeps every leg within these (a requested
    # duration is honoured if the pose limits allow it; pre-flight then checks the legs).
    max_leg_speed_m_s: float = 0.09
    max_leg_acceleration_m_s2: float = 0.9
    max_leg_jerk_m_s3: float = 9.0

    def __post_init__(self) -> None:
        for key in (
            "max_linear_velocity_m_s",
            "max_linear_acceleration_m_s2",
            "max_linear_jerk_m_s3",
            "max_angular_velocity_rad_s",
            "max_angular_acceleration_rad_s2",
            "max_angular_jerk_rad_s3",
            "max_leg_speed_m_s",
            "max_leg_acceleration_m_s2",
            "max_leg_jerk_m_s3",
        ):
            positive(self, key)

    @property
    def max_velocity(self) -> tuple[float, ...]:
        return self.max_linear_velocity_m_s + self.max_angular_velocity_rad_s

    @property
    def max_acceleration(self) -> tuple[float, ...]:
        return self.max_linear_acceleration_m_s2 + self.max_angular_acceleration_rad_s2

    @property
    def max_jerk(self) -> tuple[float, ...]:
        return self.max_linear_jerk_m_s3 + self.max_angular_jerk_rad_s3
