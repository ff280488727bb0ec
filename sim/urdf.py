"""The twin's URDF, generated from the configuration: pure text, plus a writer.

Two files, because a URDF is a tree and the platform closes a loop:

* ``stewart_legs.urdf``: ``base_link`` (fixed) → per leg ``legN_u1`` (revolute
  about x) → ``legN_cross`` → ``legN_u2`` (revolute about y) → ``legN_cylinder``
  → ``legN_actuator`` (prismatic along z, 0 … stroke) → ``legN_rod`` →
  ``legN_tip_joint`` (fixed) → ``legN_tip`` (the platform joint centre, a frame).
* ``stewart_top.urdf``: ``top_link``, the platform with its payload, a free body.

Each leg's joint frame is the home leg axis (z from the base anchor towards the
platform anchor), so every passive angle and every stroke is 0 at home and the
loop closes there with no misfit. The twin joins each tip to the top with a
point-to-point constraint (:mod:`sim.twin`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.geometry import Platform
from hil.statics import MassModel

Array = npt.NDArray[np.float64]

LEGS_FILE = "stewart_legs.urdf"
TOP_FILE = "stewart_top.urdf"

# Featherstone needs every moving link to have mass; a config with massless
# legs gets these instead, and the twin's mass_model reports what it simulates.
MIN_LEG_PART_MASS_KG = 0.01
# The cross link's centre of mass sits on both universal-joint axes, so its
# weight goes straight into the base and never loads an actuator.
CROSS_MASS_KG = 0.01
CROSS_INERTIA_KG_M2 = 1e-6
# Per-axis universal-joint range beyond the joint cone: one axis angle never
# exceeds the cone angle (cos θ = cos a · cos b), so these never bind inside
# the workspace the guard allows, unlike the paper's one-sided limits.
JOINT_RANGE_MARGIN_RAD = math.radians(10.0)
PLATE_THICKNESS_M = 0.01


@dataclass(frozen=True)
class LegFrame:
    """Where leg i's joint chain starts and how it is turned."""

    origin_m: Array  # (3,) the base anchor B_i
    rotation: Array  # (3, 3) columns x, y, z of the leg frame; z = home leg axis
    rpy_rad: tuple[float, float, float]


@dataclass(frozen=True)
class UrdfModel:
    """The two URDF texts and the numbers the twin needs to close the loop."""

    legs_text: str
    top_text: str
    frames: tuple[LegFrame, ...]
    home_leg_m: Array  # (6,) tip offset along z in each rod frame
    cylinder_com_m: float  # along z in each cylinder frame
    rod_com_m: float  # along z in each rod frame, from the base anchor at stroke 0
    mass_model: MassModel  # the masses as simulated (leg-part floors applied)


def leg_frame(base_anchor: Array, axis: Array) -> LegFrame:
    """A right-handed frame at the base anchor with z along the home leg axis."""
    z = axis / np.linalg.norm(axis)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=1)
    return LegFrame(np.asarray(base_anchor, dtype=np.float64), rot, rpy_from_matrix(rot))


def rpy_from_matrix(r: Array) -> tuple[float, float, float]:
    """URDF fixed-axis roll, pitch, yaw with R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    if abs(math.cos(pitch)) < 1e-9:
        # Gimbal lock: roll and yaw share an axis, put it all in yaw.
        return 0.0, pitch, math.atan2(-float(r[0, 1]), float(r[1, 1]))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return roll, pitch, yaw


def effective_mass_model(config: Config) -> MassModel:
    """The configured mass model with the leg-part floors the twin needs."""
    act = config.actuator
    floored = dataclasses.replace(
        act,
        cylinder_mass_kg=max(act.cylinder_mass_kg, MIN_LEG_PART_MASS_KG),
        rod_mass_kg=max(act.rod_mass_kg, MIN_LEG_PART_MASS_KG),
    )
    return MassModel.from_sections(config.payload, floored, config.geometry.platform_radius_m)


def _f(v: float) -> str:
    return f"{v:.17g}"


def _xyz(v: Array | tuple[float, ...]) -> str:
    return " ".join(_f(float(c)) for c in v)


def _inertial(mass: float, com: Array | tuple[float, ...], inertia: Array) -> str:
    i = inertia
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_xyz(com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" '
        f'iyy="{_f(i[1, 1])}" iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/>\n'
        "    </inertial>\n"
    )


def _cylinder_visual(radius: float, length: float, centre_z: float, material: str) -> str:
    return (
        "    <visual>\n"
        f'      <origin xyz="0 0 {_f(centre_z)}" rpy="0 0 0"/>\n'
        f'      <geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/></geometry>\n'
        f'      <material name="{material}"/>\n'
        "    </visual>\n"
    )


def _rod_inertia(mass: float, radius: float, length: float) -> Array:
    """A solid cylinder along z about its centre: only the dynamics see this."""
    transverse = mass * (3 * radius**2 + length**2) / 12
    return np.diag([transverse, transverse, mass * radius**2 / 2])


_MATERIALS = (
    '  <material name="grey"><color rgba="0.55 0.55 0.6 1"/></material>\n'
    '  <material name="steel"><color rgba="0.8 0.8 0.85 1"/></material>\n'
    '  <material name="blue"><color rgba="0.2 0.35 0.7 1"/></material>\n'
    '  <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>\n'
)


def build_urdf(config: Config, platform: Platform) -> UrdfModel:
    """Both URDF texts for this geometry, masses and stroke. No I/O."""
    act = config.actuator
    radius = config.sim.leg_radius_m
    mass = effective_mass_model(config)
    frames = tuple(leg_frame(platform.base[i], platform.home_axis[i]) for i in range(6))
    home = np.asarray(platform.home_leg_m, dtype=np.float64)
    # Visual and inertial lengths: twice the centre-of-mass distance, i.e. uniform
    # parts; the statics only see the mass and its centre, which come from the config.
    cyl_len = max(2 * act.cylinder_com_m, 2 * radius)
    rod_len = max(2 * act.rod_com_m, 2 * radius)
    cone = max(platform.base_cone_rad, platform.platform_cone_rad) + JOINT_RANGE_MARGIN_RAD
    cross_inertia = np.eye(3) * CROSS_INERTIA_KG_M2
    base_r = float(np.max(np.linalg.norm(platform.base, axis=1))) + 2 * radius

    out = ['<?xml version="1.0"?>\n', '<robot name="stewart_legs">\n', _MATERIALS]
    out.append(
        '  <link name="base_link">\n'
        + _inertial(0.0, (0.0, 0.0, 0.0), np.zeros((3, 3)))
        + _cylinder_visual(base_r, PLATE_THICKNESS_M, -PLATE_THICKNESS_M / 2, "grey")
        + "  </link>\n"
    )
    for i, fr in enumerate(frames):
        n = i + 1
        rod_com_z = float(home[i]) - act.rod_com_m
        out.append(
            f'  <joint name="leg{n}_u1" type="revolute">\n'
            f'    <parent link="base_link"/>\n    <child link="leg{n}_cross"/>\n'
            f'    <origin xyz="{_xyz(fr.origin_m)}" rpy="{_xyz(fr.rpy_rad)}"/>\n'
            '    <axis xyz="1 0 0"/>\n'
            f'    <limit lower="{_f(-cone)}" upper="{_f(cone)}" effort="0" velocity="100"/>\n'
            "  </joint>\n"
            f'  <link name="leg{n}_cross">\n'
            + _inertial(CROSS_MASS_KG, (0.0, 0.0, 0.0), cross_inertia)
            + "  </link>\n"
            f'  <joint name="leg{n}_u2" type="revolute">\n'
            f'    <parent link="leg{n}_cross"/>\n    <child link="leg{n}_cylinder"/>\n'
            '    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
            '    <axis xyz="0 1 0"/>\n'
            f'    <limit lower="{_f(-cone)}" upper="{_f(cone)}" effort="0" velocity="100"/>\n'
            "  </joint>\n"
            f'  <link name="leg{n}_cylinder">\n'
            + _inertial(
                mass.cylinder_mass_kg,
                (0.0, 0.0, act.cylinder_com_m),
                _rod_inertia(mass.cylinder_mass_kg, radius, cyl_len),
            )
            + _cylinder_visual(radius, cyl_len, cyl_len / 2, "blue")
            + "  </link>\n"
            f'  <joint name="leg{n}_actuator" type="prismatic">\n'
            f'    <parent link="leg{n}_cylinder"/>\n    <child link="leg{n}_rod"/>\n'
            '    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="0" upper="{_f(act.stroke_m)}" '
            f'effort="{_f(act.max_force_n)}" velocity="{_f(act.max_speed_m_s)}"/>\n'
            "  </joint>\n"
            f'  <link name="leg{n}_rod">\n'
            + _inertial(
                mass.rod_mass_kg,
                (0.0, 0.0, rod_com_z),
                _rod_inertia(mass.rod_mass_kg, radius * 0.6, rod_len),
            )
            + _cylinder_visual(radius * 0.6, rod_len, float(home[i]) - rod_len / 2, "steel")
            + "  </link>\n"
            f'  <joint name="leg{n}_tip_joint" type="fixed">\n'
            f'    <parent link="leg{n}_rod"/>\n    <child link="leg{n}_tip"/>\n'
            f'    <origin xyz="0 0 {_f(float(home[i]))}" rpy="0 0 0"/>\n'
            "  </joint>\n"
            f'  <link name="leg{n}_tip">\n'
            + _inertial(0.0, (0.0, 0.0, 0.0), np.zeros((3, 3)))
            + "  </link>\n"
        )
    out.append("</robot>\n")

    plat_r = float(np.max(np.linalg.norm(platform.plat, axis=1))) + 2 * radius
    top = (
        '<?xml version="1.0"?>\n<robot name="stewart_top">\n'
        + _MATERIALS
        + '  <link name="top_link">\n'
        + _inertial(mass.top_mass_kg, mass.com_m, mass.inertia_kg_m2)
        + _cylinder_visual(plat_r, PLATE_THICKNESS_M, PLATE_THICKNESS_M / 2, "orange")
        + "  </link>\n</robot>\n"
    )
    return UrdfModel(
        legs_text="".join(out),
        top_text=top,
        frames=frames,
        home_leg_m=home,
        cylinder_com_m=act.cylinder_com_m,
        rod_com_m=act.rod_com_m,
        mass_model=mass,
    )


def write_urdf(model: UrdfModel, directory: str | Path) -> tuple[Path, Path]:
    """Write both files into ``directory`` (created); return (legs, top) paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    legs = d / LEGS_FILE
    top = d / TOP_FILE
    legs.write_text(model.legs_text, encoding="utf-8")
    top.write_text(model.top_text, encoding="utf-8")
    return legs, top
