"""The generated URDF: loads in another URDF tool, is the documented tree, closes at home."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import leg_vectors
from hil.rotation import rotation_matrices
from sim.urdf import build_urdf, rpy_from_matrix, write_urdf


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory, leg_config: Config,
          leg_platform: Platform) -> tuple[Path, Path]:
    return write_urdf(build_urdf(leg_config, leg_platform), tmp_path_factory.mktemp("urdf"))


def test_build_is_pure_text(leg_config: Config, leg_platform: Platform) -> None:
    a = build_urdf(leg_config, leg_platform)
    b = build_urdf(leg_config, leg_platform)
    assert a.legs_text == b.legs_text and a.top_text == b.top_text
    assert a.legs_text.startswith("<?xml")


def test_tree_loads_in_yourdfpy(files: tuple[Path, Path], leg_config: Config) -> None:
    legs = yourdfpy.URDF.load(str(files[0]), load_meshes=False)
    assert legs.validate()
    assert legs.base_link == "base_link"
    types = {n: j.type for n, j in legs.joint_map.items()}
    for i in range(1, 7):
        assert types[f"leg{i}_u1"] == "revolute"
        assert types[f"leg{i}_u2"] == "revolute"
        assert types[f"leg{i}_actuator"] == "prismatic"
        assert types[f"leg{i}_tip_joint"] == "fixed"
        j = legs.joint_map[f"leg{i}_actuator"]
        assert j.parent == f"leg{i}_cylinder" and j.child == f"leg{i}_rod"
        assert j.limit.lower == 0.0
        assert j.limit.upper == pytest.approx(leg_config.actuator.stroke_m)
        assert j.limit.effort == pytest.approx(leg_config.actuator.max_force_n)
        # The universal joint's range is symmetric, unlike the paper's one-sided limits.
        u1 = legs.joint_map[f"leg{i}_u1"].limit
        assert u1.lower == pytest.approx(-u1.upper) and u1.upper > np.radians(45)
    assert legs.num_actuated_joints == 18


def test_tips_sit_on_the_platform_anchors_at_home(files: tuple[Path, Path],
                                                  leg_platform: Platform) -> None:
    legs = yourdfpy.URDF.load(str(files[0]), load_meshes=False)
    legs.update_cfg(np.zeros(legs.num_actuated_joints))
    anchors = leg_platform.plat + np.array([0.0, 0.0, leg_platform.home_height_m])
    for i in range(6):
        tip = legs.get_transform(f"leg{i + 1}_tip", "base_link")[:3, 3]
        np.testing.assert_allclose(tip, anchors[i], atol=1e-9)


def test_tree_reaches_a_moved_pose_with_the_ik_lengths(files: tuple[Path, Path],
                                                       leg_config: Config,
                                                       leg_platform: Platform) -> None:
    # Point each leg along its IK leg vector by its two universal angles and
    # extend it by the stroke: the tip must land on the moved anchor.
    legs = yourdfpy.URDF.load(str(files[0]), load_meshes=False)
    model = build_urdf(leg_config, leg_platform)
    pose = np.array([0.02, -0.01, 0.1, np.radians(5), np.radians(-8), np.radians(12)])
    vec = leg_vectors(leg_platform, pose)[0]
    cfg = {}
    for i, fr in enumerate(model.frames):
        d = fr.rotation.T @ (vec[i] / np.linalg.norm(vec[i]))
        # d = Rx(a)·Ry(b)·z = (sin b, −sin a cos b, cos a cos b)
        b = np.arcsin(d[0])
        a = np.arctan2(-d[1], d[2])
        cfg[f"leg{i + 1}_u1"] = a
        cfg[f"leg{i + 1}_u2"] = b
        cfg[f"leg{i + 1}_actuator"] = np.linalg.norm(vec[i]) - leg_platform.home_leg_m[i]
    legs.update_cfg(cfg)
    r = rotation_matrices(pose[None, 3:], leg_platform.euler)[0]
    centre = pose[:3] + np.array([0.0, 0.0, leg_platform.home_height_m])
    for i in range(6):
        tip = legs.get_transform(f"leg{i + 1}_tip", "base_link")[:3, 3]
        np.testing.assert_allclose(tip, centre + r @ leg_platform.plat[i], atol=1e-9)


def test_top_carries_platform_and_payload(files: tuple[Path, Path], leg_config: Config) -> None:
    top = yourdfpy.URDF.load(str(files[1]), load_meshes=False)
    link = top.link_map["top_link"]
    assert link.inertial.mass == pytest.approx(
        leg_config.payload.platform_mass_kg + leg_config.payload.payload_mass_kg
    )


def test_leg_masses_are_the_configured_ones(leg_config: Config, leg_platform: Platform,
                                            files: tuple[Path, Path]) -> None:
    legs = yourdfpy.URDF.load(str(files[0]), load_meshes=False)
    cyl = legs.link_map["leg1_cylinder"].inertial
    rod = legs.link_map["leg1_rod"].inertial
    assert cyl.mass == pytest.approx(leg_config.actuator.cylinder_mass_kg)
    assert rod.mass == pytest.approx(leg_config.actuator.rod_mass_kg)
    assert cyl.origin[2, 3] == pytest.approx(leg_config.actuator.cylinder_com_m)
    # The rod's centre of mass is rod_com_m below the tip (the platform joint).
    assert leg_platform.home_leg_m[0] - rod.origin[2, 3] == pytest.approx(
        leg_config.actuator.rod_com_m
    )
    # The cross links sit on the joint axes: no lever arm, no actuator load.
    cross = legs.link_map["leg1_cross"].inertial
    np.testing.assert_allclose(cross.origin[:3, 3], 0.0)


def test_rpy_round_trip() -> None:
    rng = np.random.default_rng(3)
    for angles in rng.uniform(-1.4, 1.4, size=(50, 3)):
        r = rotation_matrices(angles[None], "zyx")[0]
        np.testing.assert_allclose(rpy_from_matrix(r), angles, atol=1e-12)
