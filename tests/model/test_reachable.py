"""The fast workspace path: ``leg_frames`` equals the batched kinematics to rounding, and
``reachable``/``Reachability`` give exactly ``evaluate(...).ok``, near every limit too."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.config import Config
from hil.geometry import Platform
from hil.kinematics import inverse_kinematics, leg_frames, pose_jacobian, twist_jacobian
from hil.rotation import rotation_matrices
from hil.workspace import DECISION_GUARD, Reachability, evaluate, reachable

SPAN = np.array([0.12, 0.12, 0.12, 0.5, 0.5, 0.8])
QUANTITIES = ("stroke_min", "stroke_max", "base_cone", "platform_cone", "condition")
CONDITION_BINDS = 4.6


def platforms(config: Config) -> dict[str, Platform]:
    return {
        "zyx": Platform.from_config(config),
        "xyz": Platform.from_config(config.replace("geometry", euler="xyz")),
        # The shipped limit (40) is never the binding one inside the strokes (5.7 at most);
        # at 4.6 it is, so the SVD-free bound and its fallbacks decide real poses.
        "low_condition": Platform.from_config(config.replace("geometry", max_condition=CONDITION_BINDS)),
    }


@pytest.fixture(scope="module", params=["zyx", "xyz", "low_condition"])
def plat(request: pytest.FixtureRequest, config: Config) -> Platform:
    return platforms(config)[request.param]


offsets = arrays(np.float64, (7, 6), elements=st.floats(-1.0, 1.0))


@given(unit=offsets)
def test_leg_frames_are_the_batched_kinematics(config: Config, unit: np.ndarray) -> None:
    for platform in platforms(config).values():
        q = platform.neutral_pose + unit * SPAN
        f = leg_frames(platform, q)
        jac = twist_jacobian(platform, q)
        jac[:, :, 3:] /= platform.char_length_m
        np.testing.assert_allclose(f.jac_t, jac.transpose(0, 2, 1), rtol=0, atol=1e-14)
        np.testing.assert_allclose(f.length, inverse_kinematics(platform, q), rtol=0, atol=1e-14)
        legs = f.unit
        np.testing.assert_allclose(f.cos_base, np.einsum("nci,ic->ni", legs, platform.home_axis),
                                   rtol=0, atol=1e-14)
        r = rotation_matrices(q[:, 3:], platform.euler)
        in_platform = np.einsum("nji,njk->nik", r, legs)  # Rᵀu
        np.testing.assert_allclose(f.cos_platform,
                                   np.einsum("nci,ic->ni", in_platform, platform.home_axis),
                                   rtol=0, atol=1e-14)
        vel = np.roll(unit, 1, axis=0) * np.array([0.1, 0.1, 0.1, 1.0, 1.0, 1.0])
        _, pj = pose_jacobian(platform, q)
        np.testing.assert_allclose(f.leg_rates(vel), np.einsum("nij,nj->ni", pj, vel),
                                   rtol=0, atol=1e-14)


@given(unit=arrays(np.float64, (13, 6), elements=st.floats(-1.0, 1.0)))
def test_reachable_is_evaluate_ok_on_random_poses(config: Config, unit: np.ndarray) -> None:
    for platform in platforms(config).values():
        q = platform.neutral_pose + unit * SPAN
        expected = evaluate(platform, q).ok
        assert reachable(platform, q).tolist() == expected.tolist()
        check = Reachability(platform)
        assert check.all_ok(q) == bool(expected.all())
        for row in range(len(q)):  # one at a time, the reference kept between calls
            assert bool(check.ok(q[row])[0]) == bool(expected[row])


def boundary_poses(platform: Platform, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per ray from the neutral pose that leaves the workspace, the last reachable pose
    along it, bisected to the bit."""
    start = platform.neutral_pose
    rays = rays[~evaluate(platform, start + rays).ok]
    lo = np.zeros(len(rays))
    hi = np.full(len(rays), 1.0)
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        ok = evaluate(platform, start + mid[:, None] * rays).ok
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return start + lo[:, None] * rays, rays


def binding(platform: Platform, pose: np.ndarray) -> str:
    margins = evaluate(platform, pose).min_margins()
    return min(margins, key=lambda k: margins[k])


def test_reachable_is_evaluate_ok_at_every_limit(plat: Platform) -> None:
    rng = np.random.default_rng(20)
    rays = rng.normal(size=(600, 6))
    rays *= 1.5 * SPAN / np.abs(rays).max(axis=1, keepdims=True)
    edge, rays = boundary_poses(plat, rays)
    # Poses on the boundary to the bit and at 1e-15 .. 1e-6 of the way to either side.
    scales = [0.0, *(s * k for s in (1e-15, 1e-13, 1e-11, 1e-9, 1e-7, 1e-6) for k in (-1, 1))]
    near = np.concatenate([edge + s * rays for s in scales])
    expected = evaluate(plat, near).ok
    assert 0.2 < expected.mean() < 0.8  # both sides of the boundary are in the sample
    check = Reachability(plat)
    assert check.ok(near).tolist() == expected.tolist()
    assert check.fallbacks > 0  # the guard band did send the closest ones to evaluate
    assert reachable(plat, near).tolist() == expected.tolist()
    # In stop-sized batches (13 poses), as the follower asks.
    for k in range(0, len(near), 13):
        assert check.all_ok(near[k:k + 13]) == bool(expected[k:k + 13].all())
    # Every limit is the binding one somewhere in the sample: the strokes and cones in
    # the shipped geometry, the condition number where its limit is lowered.
    limits = {binding(plat, pose) for pose in edge}
    low_condition = plat.max_condition == CONDITION_BINDS
    wanted = {"condition"} if low_condition else set(QUANTITIES) - {"condition"}
    assert wanted <= limits, limits


def test_references_are_kept_and_added_when_too_far(config: Config) -> None:
    platform = platforms(config)["low_condition"]  # Weyl's radius is small: 0.03
    near = platform.neutral_pose + np.array([0.001, 0, 0, 0, 0, 0])
    far = platform.neutral_pose + np.array([0.02, 0, 0, 0, 0, 0.1])
    assert evaluate(platform, np.array([near, far])).ok.all()  # premise: both reachable
    check = Reachability(platform)
    for _ in range(5):
        assert check.ok(near).tolist() == [True]
    assert check.svds == 1  # one reference serves the same neighbourhood
    assert check.ok(far).tolist() == [True]
    assert check.svds == 2  # too far from the first reference: a second one
    for q in (near, far, near, far):
        assert check.ok(q).tolist() == [True]
    assert check.svds == 2  # both are kept
    assert check.fallbacks == 0


def test_a_pose_within_the_guard_of_a_limit_is_left_to_evaluate(platform: Platform) -> None:
    # z up to the stroke's end: stroke_max is the binding limit, met exactly by bisection.
    up = np.zeros((1, 6))
    up[0, 2] = 0.3
    edge, _ = boundary_poses(platform, up)
    check = Reachability(platform)
    for dz in (0.0, DECISION_GUARD / 10, -DECISION_GUARD / 10):
        q = edge + np.array([0, 0, dz, 0, 0, 0])
        assert check.ok(q).tolist() == evaluate(platform, q).ok.tolist()
    assert check.fallbacks == 3


def test_reachable_refuses_bad_poses(platform: Platform) -> None:
    from hil.errors import InputError

    with pytest.raises(InputError, match="6 values"):
        reachable(platform, [0.0, 0.0])
    with pytest.raises(InputError, match="finite"):
        reachable(platform, [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])
