"""[mavlink] and [cueing] sections."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import in_range, positive


@dataclass(frozen=True)
class MavlinkConfig:
    SECTION: ClassVar[str] = "mavlink"
    connection: str = "udpin:127.0.0.1:14550"
    loss_timeout_s: float = 0.5
    fade_in_s: float = 2.0
    heartbeat_period_s: float = 1.0
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    system_id: int = 250

    def __post_init__(self) -> None:
        positive(self, "loss_timeout_s")
        positive(self, "fade_in_s")
        positive(self, "heartbeat_period_s")
        in_range(self, "component_id", 1, 255)
        in_range(self, "system_id", 1, 255)


@dataclass(frozen=True)
class CueingConfig:
    SECTION: ClassVar[str] = "cueing"
    translational_scale: float = 0.5
    translational_limit_m_s2: float = 5.0
    translational_hp_omega_rad_s: float = 2.5
    translational_hp_zeta: float = 1.0
    translational_hp_break_rad_s: float = 0.25
    rotational_scale: float = 0.5
    rotational_hp_omega_rad_s: float = 1.0
    tilt_lp_omega_rad_s: float = 2.0
    tilt_rate_limit_deg_s: float = 3.0
    tilt_max_deg: float = 12.0

    def __post_init__(self) -> None:
        in_range(self, "translational_scale", 0.0, 1.0)
        positive(self, "translational_limit_m_s2")
        positive(self, "translational_hp_omega_rad_s")
        positive(self, "translational_hp_zeta")
        positive(self, "translational_hp_break_rad_s")
        in_range(self, "rotational_scale", 0.0, 1.0)
        positive(self, "rotational_hp_omega_rad_s")
        positive(self, "tilt_lp_omega_rad_s")
        positive(self, "tilt_rate_limit_deg_s")
        in_range(self, "tilt_max_deg", 0.0, 45.0)
