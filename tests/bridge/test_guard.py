import math

import numpy as np
import pytest

from hil.geometry import Platform
from hil.guard import Guard, GuardViolation
from hil.kinematics import ik_one
from hil.workspace import evaluate, first_violation_one, violations


def test_single_pose_path_agrees_with_the_batch(platform: Platform) -> None:
    rng = np.random.default_rng(9)
    q = rng.uniform(-0.4, 0.4, (400, 6))
    q[:, 2] = rng.uniform(-0.05, 0.25, 400)
    kinds = set()
    for row in q:
        batch = violations(evaluate(platform, row), first_only=True)
        one = first_violation_one(platform, list(row))
        assert (one is None) == (not batch)
        if one is not None:
            b = batch[0]
            assert (one.leg, one.quantity) == (b.leg, b.quantity)
            assert one.value == pytest.approx(b.value, abs=1e-12)
            kinds.add(one.quantity)
    assert {"stroke_min", "stroke_max", "base_cone"} <= kinds


def _stroke(platform: Platform, pose: list[float]) -> list[float]:
    return [a - float(b) for a, b in zip(ik_one(platform, pose), platform.home_leg_m, strict=True)]


def test_guard_passes_valid_and_refuses_the_rest(platform: Platform) -> None:
    g = Guard(platform)
    pose = [0.0, 0.0, 0.1, 0.0, 0.0, 0.2]
    g.check(0.0, pose, _stroke(platform, pose))
    # The stroke values themselves are checked, whatever pose they claim to come from.
    with pytest.raises(GuardViolation, match="leg 4 stroke_max"):
        g.check(1.0, pose, [0.1, 0.1, 0.1, 0.2, 0.1, 0.1])
    with pytest.raises(GuardViolation, match="stroke_min"):
        g.check(1.0, pose, [0.1, -0.001, 0.1, 0.1, 0.1, 0.1])
    with pytest.raises(GuardViolation, match="stroke_finite"):
        g.check(1.0, pose, [0.1, math.nan, 0.1, 0.1, 0.1, 0.1])
    with pytest.raises(GuardViolation, match="pose_finite"):
        g.check(1.0, [0, 0, math.inf, 0, 0, 0], [0.1] * 6)
    bad = [0.0, 0.0, 0.1, math.radians(15), math.radians(20), math.radians(30)]
    with pytest.raises(GuardViolation, match=r"guard at t=2\.000 s: leg 3 stroke_max"):
        g.check(2.0, bad, [min(s, 0.19) for s in _stroke(platform, bad)])
    assert g.refused == 5 and g.checked == 6
