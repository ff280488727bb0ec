"""[mavlink] and [cueing] sections.

The defaults of both sections are repeated in ``hil/default.toml``; a test keeps
the two identical. docs/mavlink.md explains every key and its reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import in_range, positive, require


@dataclass(frozen=True)
class MavlinkConfig:
    SECTION: ClassVar[str] = "mavlink"
    # Loopback only by default: whoever reaches this port moves a machine.
    connection: str = "udpin:127.0.0.1:14550"
    loss_timeout_s: float = 0.5
    fade_out_s: float = 1.0
    fade_in_s: float = 2.0
    heartbeat_period_s: float = 1.0
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    system_id: int = 250
    # Upper bound on datagrams read per poll, so a flooding sender cannot
    # starve the control loop; the newest sample still wins.
    max_reads_per_poll: int = 2000
    # Of those, the locked source's newest this many per kind of datagram, and of
    # the rest the newest up to max_decode_per_poll in all, are decoded
    # (hil.mavlink.triage); the others are superseded, never decoded or used.
    max_decode_per_kind: int = 64
    max_decode_per_poll: int = 256

    def __post_init__(self) -> None:
        require(bool(self.connection.strip()), self, "connection", "must not be empty")
        positive(self, "loss_timeout_s")
        positive(self, "fade_out_s")
        positive(self, "fade_in_s")
        positive(self, "heartbeat_period_s")
        in_range(self, "component_id", 1, 255)
        in_range(self, "system_id", 1, 255)
        in_range(self, "max_reads_per_poll", 1, 1_000_000)
        in_range(self, "max_decode_per_kind", 1, 1_000_000)
        in_range(self, "max_decode_per_poll", 1, 1_000_000)


@dataclass(frozen=True)
class CueingConfig:
    """Classical washout (Reid & Nahon). Angles in degrees, frequencies in rad/s."""

    SECTION: ClassVar[str] = "cueing"
    translational_scale: float = 0.5
    # Applied to the scaled, gravity-free acceleration. 0.5 m/s² keeps a
    # sustained step inside about 6 cm with the filter below.
    translational_limit_m_s2: float = 0.5
    translational_hp_omega_rad_s: float = 2.5
    translational_hp_zeta: float = 1.0
    translational_hp_break_rad_s: float = 0.25
    rotational_scale: float = 0.5
    # Applied to the scaled body rate; bounds the rotational channel's excursion.
    rotational_limit_rad_s: float = 0.5
    rotational_hp_omega_rad_s: float = 1.0
    rotational_hp_zeta: float = 1.0
    tilt_lp_omega_rad_s: float = 2.0
    tilt_lp_zeta: float = 1.0
    tilt_rate_limit_deg_s: float = 3.0
    tilt_max_deg: float = 12.0

    def __post_init__(self) -> None:
        in_range(self, "translational_scale", 0.0, 1.0)
        positive(self, "translational_limit_m_s2")
        positive(self, "translational_hp_omega_rad_s")
        positive(self, "translational_hp_zeta")
        positive(self, "translational_hp_break_rad_s")
        in_range(self, "rotational_scale", 0.0, 1.0)
        positive(self, "rotational_limit_rad_s")
        positive(self, "rotational_hp_omega_rad_s")
        positive(self, "rotational_hp_zeta")
        positive(self, "tilt_lp_omega_rad_s")
        positive(self, "tilt_lp_zeta")
        positive(self, "tilt_rate_limit_deg_s")
        in_range(self, "tilt_max_deg", 0.0, 45.0)
