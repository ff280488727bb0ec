"""[sim] section: the PyBullet twin's physics settings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from hil.configbase import in_range, non_negative, positive


@dataclass(frozen=True)
class SimConfig:
    SECTION: ClassVar[str] = "sim"
    physics_hz: float = 240.0
    interpolation: Literal["bspline", "linear", "hold"] = "bspline"
    constraint_max_force_n: float = 1e5
    leg_radius_m: float = 0.02
    snapshot_width_px: int = 640
    snapshot_height_px: int = 480
    gap_warn_m: float = 1e-5

    def __post_init__(self) -> None:
        in_range(self, "physics_hz", 60.0, 10000.0)
        positive(self, "constraint_max_force_n")
        positive(self, "leg_radius_m")
        in_range(self, "snapshot_width_px", 16, 4096)
        in_range(self, "snapshot_height_px", 16, 4096)
        non_negative(self, "gap_warn_m")
