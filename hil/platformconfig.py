"""The platform's own config sections: anchors and joints, the actuators, the payload.

The model (geometry, rotation, kinematics, workspace, statics, sizing) is built from
these alone, so it imports nothing above it; ``hil.config`` gathers them with the
other sections into ``Config``. ``PlatformSections`` is what the model asks of a whole
config: ``Config`` has it, and so does anything else with these three sections.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol

from hil.configbase import in_range, non_negative, positive, require

EulerOrder = Literal["zyx", "xyz"]


@dataclass(frozen=True)
class GeometryConfig:
    """Anchor layout and joint limits.

    Legs 2k and 2k+1 (0-based) share base pair k; legs 2k+1 and 2k+2 share a
    platform pair, so each leg crosses to the neighbouring pair (docs/geometry.md).
    """

    SECTION: ClassVar[str] = "geometry"
    base_radius_m: float = 0.200
    platform_radius_m: float = 0.200
    half_angle_deg: float = 12.0
    base_pair_centres_deg: tuple[float, float, float] = (210.0, 90.0, 330.0)
    platform_pair_centres_deg: tuple[float, float, float] = (270.0, 150.0, 30.0)
    home_height_m: float = 0.2575
    neutral_z_m: float = 0.100
    base_cone_deg: float = 45.0
    platform_cone_deg: float = 45.0
    max_condition: float = 40.0
    euler: EulerOrder = "zyx"

    def __post_init__(self) -> None:
        positive(self, "base_radius_m")
        positive(self, "platform_radius_m")
        in_range(self, "half_angle_deg", 0.0, 60.0, open_lo=True, open_hi=True)
        in_range(self, "base_pair_centres_deg", -360.0, 360.0)
        in_range(self, "platform_pair_centres_deg", -360.0, 360.0)
        positive(self, "home_height_m")
        # Above home (the retracted end), and whether the stroke reaches it is
        # checked with the actuator in Platform.from_sections.
        in_range(self, "neutral_z_m", 0.0, 10.0)
        in_range(self, "base_cone_deg", 0.0, 90.0, open_lo=True, open_hi=True)
        in_range(self, "platform_cone_deg", 0.0, 90.0, open_lo=True, open_hi=True)
        in_range(self, "max_condition", 1.0, 1e9, open_lo=True)
        require(self.euler in ("zyx", "xyz"), self, "euler", "must be 'zyx' or 'xyz'")


@dataclass(frozen=True)
class ActuatorConfig:
    """One lead-screw actuator: stroke from the retracted home, screw, limits, leg masses.

    The cylinder turns with the leg about the base joint, its centre of mass
    ``cylinder_com_m`` from that joint; the rod slides in it, its centre of mass
    ``rod_com_m`` from the platform joint. Both are used by statics and the twin.
    """

    SECTION: ClassVar[str] = "actuator"
    stroke_m: float = 0.190
    lead_m: float = 0.005
    max_speed_m_s: float = 0.100
    max_force_n: float = 250.0
    end_margin_m: float = 0.001
    time_constant_s: float = 0.010
    cylinder_mass_kg: float = 0.0
    cylinder_com_m: float = 0.08
    rod_mass_kg: float = 0.0
    rod_com_m: float = 0.08

    def __post_init__(self) -> None:
        positive(self, "stroke_m")
        positive(self, "lead_m")
        positive(self, "max_speed_m_s")
        positive(self, "max_force_n")
        non_negative(self, "end_margin_m")
        require(self.end_margin_m < self.stroke_m / 2, self, "end_margin_m", "must be < stroke_m/2")
        positive(self, "time_constant_s")
        non_negative(self, "cylinder_mass_kg")
        non_negative(self, "cylinder_com_m")
        non_negative(self, "rod_mass_kg")
        non_negative(self, "rod_com_m")


@dataclass(frozen=True)
class PayloadConfig:
    """What the platform carries: the top plate and a payload at an offset (platform frame)."""

    SECTION: ClassVar[str] = "payload"
    platform_mass_kg: float = 14.0
    payload_mass_kg: float = 20.0
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        positive(self, "platform_mass_kg")
        in_range(self, "payload_mass_kg", 0.0, 1000.0)
        in_range(self, "com_offset_m", -1.0, 1.0)
        in_range(self, "gravity_m_s2", 0.0, 100.0)

    @property
    def total_mass_kg(self) -> float:
        return self.platform_mass_kg + self.payload_mass_kg


class PlatformSections(Protocol):
    """The sections of a config the platform model reads (``Config`` is one)."""

    @property
    def geometry(self) -> GeometryConfig: ...

    @property
    def actuator(self) -> ActuatorConfig: ...

    @property
    def payload(self) -> PayloadConfig: ...
