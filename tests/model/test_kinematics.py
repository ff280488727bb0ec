import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.config import Config
from hil.errors import ConvergenceError, InputError
from hil.geometry import Platform
from hil.kinematics import (
    forward_kinematics,
    forward_kinematics_result,
    ik_one,
    inverse_kinematics,
    leg_vectors,
    pose_jacobian,
    twist_jacobian,
)
from hil.rotation import angular_velocity, rotation_derivatives, rotation_matrices
from hil.workspace import evaluate

R = 0.200
H = 0.2575


def _pose_strategy() -> st.SearchStrategy[np.ndarray]:
    lim = st.floats(-0.05, 0.05)
    ang = st.floats(-0.35, 0.35)
    return st.tuples(lim, lim, st.floats(0.02, 0.17), ang, ang, ang).map(np.array)


def test_golden_home(platform: Platform) -> None:
    home = math.hypot(H, 2 * R * math.sin(math.radians(18)))
    assert inverse_kinematics(platform, np.zeros(6))[0] == pytest.approx([home] * 6, abs=1e-12)
    assert home == pytest.approx(0.285630689, abs=1e-9)


def test_golden_lift_100mm(platform: Platform) -> None:
    expect = math.hypot(H + 0.1, 2 * R * math.sin(math.radians(18)))
    got = inverse_kinematics(platform, [0, 0, 0.1, 0, 0, 0])[0]
    assert got == pytest.approx([expect] * 6, abs=1e-12)
    assert expect == pytest.approx(0.378265635, abs=1e-9)


def test_golden_yaw_30(platform: Platform) -> None:
    # Yaw +30° opens legs 1, 3, 5 from a 36° to a 66° anchor separation and closes 2, 4, 6 to 6°.
    z = H + 0.1
    long = math.hypot(z, 2 * R * math.sin(math.radians(33)))
    short = math.hypot(z, 2 * R * math.sin(math.radians(3)))
    got = inverse_kinematics(platform, [0, 0, 0.1, 0, 0, math.radians(30)])[0]
    assert got == pytest.approx([long, short, long, short, long, short], abs=1e-12)
    assert (long, short) == pytest.approx((0.418649398, 0.358112410), abs=1e-9)


def test_anchors_not_swapped(platform: Platform) -> None:
    # Base anchors lie in the base plane; leg 1 starts at 222° on the base.
    assert np.allclose(platform.base[:, 2], 0)
    a = math.degrees(math.atan2(platform.base[0, 1], platform.base[0, 0])) % 360
    assert a == pytest.approx(222.0)
    v = leg_vectors(platform, [0, 0, 0, 0, 0, 0])[0]
    assert np.allclose(v[:, 2], H)


@given(st.floats(-0.6, 0.6))
def test_pure_yaw_gives_three_equal_pairs(yaw: float) -> None:
    from hil.config import load_config

    pl = Platform.from_config(load_config())
    lengths = inverse_kinematics(pl, [0, 0, 0.1, 0, 0, yaw])[0]
    assert np.allclose(lengths[0::2], lengths[0], atol=1e-12)
    assert np.allclose(lengths[1::2], lengths[1], atol=1e-12)


@given(st.floats(-0.1, 0.3))
def test_pure_z_gives_six_equal_legs(z: float) -> None:
    from hil.config import load_config

    pl = Platform.from_config(load_config())
    lengths = inverse_kinematics(pl, [0, 0, z, 0, 0, 0])[0]
    assert np.allclose(lengths, lengths[0], atol=1e-12)
    assert lengths[0] == pytest.approx(math.hypot(H + z, 2 * R * math.sin(math.radians(18))))


def test_lengths_are_absolute_not_accumulated(platform: Platform) -> None:
    # The paper's code adds l − l_home to the previous target; here +30° then −30° is home again.
    seq = inverse_kinematics(platform, [[0, 0, 0.1, 0, 0, 0.52], [0, 0, 0.1, 0, 0, 0]])
    assert np.allclose(seq[1], inverse_kinematics(platform, [0, 0, 0.1, 0, 0, 0])[0])


@given(_pose_strategy())
def test_fk_inverts_ik(q: np.ndarray) -> None:
    from hil.config import load_config

    for order in ("zyx", "xyz"):
        pl = Platform.from_config(load_config().replace("geometry", euler=order))
        if not evaluate(pl, q).ok[0]:
            continue
        lengths = inverse_kinematics(pl, q)[0]
        res = forward_kinematics_result(pl, lengths)
        assert res.converged
        assert np.abs(res.pose[:3] - q[:3]).max() < 1e-9
        assert np.abs(res.pose[3:] - q[3:]).max() < 1e-9
        warm = forward_kinematics_result(pl, lengths, q + 1e-4)
        assert warm.converged and warm.iterations <= 3


def test_fk_refuses_impossible_lengths(platform: Platform) -> None:
    res = forward_kinematics_result(platform, [0.3, 0.3, 0.3, 0.3, 0.3, 3.0])
    assert not res.converged and res.iterations >= 1
    lo, hi = platform.home_leg_m.min(), platform.home_leg_m.max() + platform.stroke_m
    with pytest.raises(ConvergenceError) as err:
        forward_kinematics(platform, [0.3, 0.3, 0.3, 0.3, 0.3, 3.0])
    assert str(err.value).startswith("forward kinematics did not converge after "
                                     f"{res.iterations} Newton step")
    # Only the leg that no actuator can reach is named, with the range that can.
    assert str(err.value).endswith(
        f"do not close the platform; leg 6 = 3.0000 m outside the actuators' {lo:.4f}–{hi:.4f} m")


@pytest.mark.parametrize(
    "bad",
    [
        [0, 0, float("nan"), 0, 0, 0],
        [0, 0, 0, float("inf"), 0, 0],
        [0, 0, 0, 0, 0],
        [[0, 0, 0, 0, 0, 0, 0]],
        "zero",
        np.zeros((2, 3, 6)),
    ],
)
def test_bad_poses_refused(platform: Platform, bad: object) -> None:
    with pytest.raises(InputError) as exc:
        inverse_kinematics(platform, bad)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("bad", [[0.3] * 5, [0.3] * 5 + [float("nan")], [0.3] * 5 + [-1.0]])
def test_bad_lengths_refused(platform: Platform, bad: list[float]) -> None:
    with pytest.raises(InputError):
        forward_kinematics(platform, bad)


def test_single_pose_ik_matches_batch(config: Config) -> None:
    rng = np.random.default_rng(7)
    for order in ("zyx", "xyz"):
        pl = Platform.from_config(config.replace("geometry", euler=order))
        q = rng.uniform(-0.3, 0.3, (200, 6))
        batch = inverse_kinematics(pl, q)
        ref = np.linalg.norm(leg_vectors(pl, q), axis=2)
        single = np.array([ik_one(pl, list(map(float, row))) for row in q])
        assert np.abs(batch - ref).max() < 1e-14
        assert np.abs(batch - single).max() < 1e-14


def test_euler_orders_are_the_stated_products() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-1, 1, (20, 3))

    def rx(t: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])

    def ry(t: float) -> np.ndarray:
        return np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])

    def rz(t: float) -> np.ndarray:
        return np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])

    zyx = rotation_matrices(a, "zyx")
    xyz = rotation_matrices(a, "xyz")
    for i, (r, p, y) in enumerate(a):
        assert np.allclose(zyx[i], rz(y) @ ry(p) @ rx(r), atol=1e-14)
        assert np.allclose(xyz[i], rx(r) @ ry(p) @ rz(y), atol=1e-14)


@pytest.mark.parametrize("order", ["zyx", "xyz"])
def test_pose_jacobian_matches_finite_differences(config: Config, order: str) -> None:
    pl = Platform.from_config(config.replace("geometry", euler=order))
    rng = np.random.default_rng(11)
    eps = 1e-6
    for _ in range(20):
        q = rng.uniform(-0.2, 0.2, 6) + np.array([0, 0, 0.1, 0, 0, 0])
        _, jac = pose_jacobian(pl, q)
        fd = np.stack(
            [(inverse_kinematics(pl, q + eps * e)[0] - inverse_kinematics(pl, q - eps * e)[0])
             / (2 * eps) for e in np.eye(6)],
            axis=1,
        )
        assert np.abs(jac[0] - fd).max() < 1e-8


@pytest.mark.parametrize("order", ["zyx", "xyz"])
def test_twist_jacobian_matches_finite_rotation(config: Config, order: str) -> None:
    pl = Platform.from_config(config.replace("geometry", euler=order))
    rng = np.random.default_rng(5)
    q = np.array([0.01, -0.02, 0.1, 0.1, -0.15, 0.2])
    jt = twist_jacobian(pl, q)[0]
    l0 = inverse_kinematics(pl, q)[0]
    for _ in range(10):
        v = rng.normal(size=3) * 0.01
        w = rng.normal(size=3) * 0.01
        dt = 1e-6
        # Move the platform by the twist (v, ω) for dt: rotate by ω·dt in the base frame.
        r0 = rotation_matrices(q[None, 3:], order)[0]
        ang = w * dt
        th = np.linalg.norm(ang)
        k = ang / th
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        dr = np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx
        p = q[:3] + np.array([0, 0, pl.home_height_m]) + v * dt
        legs = p + (dr @ r0 @ pl.plat.T).T - pl.base
        rate = (np.linalg.norm(legs, axis=1) - l0) / dt
        assert np.abs(jt @ np.concatenate([v, w]) - rate).max() < 1e-7


@pytest.mark.parametrize("order", ["zyx", "xyz"])
def test_angular_velocity_matches_rotation_rate(order: str) -> None:
    rng = np.random.default_rng(2)
    a = rng.uniform(-0.5, 0.5, (5, 3))
    rates = rng.uniform(-1, 1, (5, 3))
    accs = rng.uniform(-1, 1, (5, 3))
    w, alpha = angular_velocity(a, rates, order, accs)
    r, dr = rotation_derivatives(a, order)
    rdot = np.einsum("nija,na->nij", dr, rates)
    skew = rdot @ np.transpose(r, (0, 2, 1))
    assert np.allclose(skew[:, 2, 1], w[:, 0], atol=1e-12)
    assert np.allclose(skew[:, 0, 2], w[:, 1], atol=1e-12)
    assert np.allclose(skew[:, 1, 0], w[:, 2], atol=1e-12)
    dt = 1e-6
    w2, _ = angular_velocity(a + rates * dt + 0.5 * accs * dt**2, rates + accs * dt, order)
    assert np.allclose((w2 - w) / dt, alpha, atol=1e-5)
