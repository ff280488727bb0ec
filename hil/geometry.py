"""The platform's anchors and home configuration, derived once from the config.

Frames: the base frame has its origin at the centre of the base anchor plane,
z up. The platform frame has its origin at the centre of the platform anchor
plane; at home it sits ``home_height_m`` above the base with no rotation. A
pose's translation is measured from that home position (the paper's T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.errors import ConfigError
from hil.platformconfig import ActuatorConfig, EulerOrder, GeometryConfig, PlatformSections

Array = npt.NDArray[np.float64]


def base_anchor_angles_deg(g: GeometryConfig) -> tuple[float, ...]:
    """Legs 2k, 2k+1 share base pair k: first the + side, then the − side."""
    out = []
    for i in range(6):
        centre = g.base_pair_centres_deg[i // 2]
        out.append((centre + (g.half_angle_deg if i % 2 == 0 else -g.half_angle_deg)) % 360.0)
    return tuple(out)


def platform_anchor_angles_deg(g: GeometryConfig) -> tuple[float, ...]:
    """Leg i meets platform pair (i+1)//2 mod 3: odd legs on its + side, even on its − side."""
    out = []
    for i in range(6):
        centre = g.platform_pair_centres_deg[((i + 1) // 2) % 3]
        out.append((centre + (g.half_angle_deg if i % 2 == 1 else -g.half_angle_deg)) % 360.0)
    return tuple(out)


def _ring(radius: float, angles_deg: tuple[float, ...]) -> Array:
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(6)], axis=1)


def _require_neutral_in_stroke(g: GeometryConfig, a: ActuatorConfig, legs: Array,
                               home_leg: Array) -> None:
    # A pure lift lengthens every leg alike; the neutral pose must leave the end
    # margin free, or every trajectory would be refused for a reason no key names.
    extension = float(np.max(np.linalg.norm(legs + np.array([0.0, 0.0, g.neutral_z_m]), axis=1) - home_leg))
    usable = a.stroke_m - a.end_margin_m
    if extension > usable:
        horiz = np.linalg.norm(legs[:, :2], axis=1)
        top = float(np.min(np.sqrt((home_leg + usable) ** 2 - horiz**2))) - g.home_height_m
        raise ConfigError(
            f"geometry.neutral_z_m = {g.neutral_z_m!r}: extends the legs {extension * 1e3:.1f} mm, "
            f"beyond the stroke less its end margin ({usable * 1e3:.1f} mm); "
            f"must be in [0, {top:.4f}] m with this actuator")


@dataclass(frozen=True, eq=False)
class Platform:
    """Everything kinematics needs, as arrays: build with :meth:`from_config`."""

    base: Array  # (6, 3) base anchors B_i in the base frame
    plat: Array  # (6, 3) platform anchors P_i in the platform frame
    home_height_m: float
    neutral_z_m: float
    stroke_m: float
    end_margin_m: float
    home_leg_m: Array  # (6,) leg lengths at home = fully retracted
    home_axis: Array  # (6, 3) unit leg vectors at home (the cone axes)
    base_cone_rad: float
    platform_cone_rad: float
    max_condition: float
    euler: EulerOrder
    char_length_m: float  # scales rotations to metres in the condition number

    @classmethod
    def from_config(cls, config: PlatformSections) -> Platform:
        return cls.from_sections(config.geometry, config.actuator)

    @classmethod
    def from_sections(cls, g: GeometryConfig, a: ActuatorConfig) -> Platform:
        base = _ring(g.base_radius_m, base_anchor_angles_deg(g))
        plat = _ring(g.platform_radius_m, platform_anchor_angles_deg(g))
        legs = plat + np.array([0.0, 0.0, g.home_height_m]) - base
        home_leg = np.linalg.norm(legs, axis=1)
        for arr in (base, plat, legs, home_leg):
            arr.setflags(write=False)
        axis = legs / home_leg[:, None]
        axis.setflags(write=False)
        _require_neutral_in_stroke(g, a, legs, home_leg)
        return cls(
            base=base,
            plat=plat,
            home_height_m=g.home_height_m,
            neutral_z_m=g.neutral_z_m,
            stroke_m=a.stroke_m,
            end_margin_m=a.end_margin_m,
            home_leg_m=home_leg,
            home_axis=axis,
            base_cone_rad=math.radians(g.base_cone_deg),
            platform_cone_rad=math.radians(g.platform_cone_deg),
            max_condition=g.max_condition,
            euler=g.euler,
            char_length_m=g.platform_radius_m,
        )

    @property
    def neutral_pose(self) -> Array:
        pose = np.zeros(6)
        pose[2] = self.neutral_z_m
        return pose

    def stroke_of(self, lengths: Array) -> Array:
        """Actuator stroke position (0 = retracted home) for leg lengths."""
        return np.asarray(lengths, dtype=np.float64) - self.home_leg_m
