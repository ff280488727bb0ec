"""Planner limits per pose coordinate (x, y, z in m; roll, pitch, yaw in rad).

Defaults and how they follow from the actuators: docs/planner.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import positive

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class PlannerConfig:
    SECTION: ClassVar[str] = "planner"
    max_linear_velocity_m_s: Triple = (0.08, 0.08, 0.08)
    max_linear_acceleration_m_s2: Triple = (0.5, 0.5, 0.5)
    max_linear_jerk_m_s3: Triple = (5.0, 5.0, 5.0)
    max_angular_velocity_rad_s: Triple = (0.5, 0.5, 0.5)
    max_angular_acceleration_rad_s2: Triple = (2.0, 2.0, 2.0)
    max_angular_jerk_rad_s3: Triple = (20.0, 20.0, 20.0)

    def __post_init__(self) -> None:
        for key in (
            "max_linear_velocity_m_s",
            "max_linear_acceleration_m_s2",
            "max_linear_jerk_m_s3",
            "max_angular_velocity_rad_s",
            "max_angular_acceleration_rad_s2",
            "max_angular_jerk_rad_s3",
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
