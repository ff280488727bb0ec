import math

import numpy as np
import pytest

from hil.config import Config
from hil.errors import WorkspaceError
from hil.geometry import Platform
from hil.workspace import evaluate, require_reachable, violations

TEST1_END = [0, 0, 0.1, math.radians(15), math.radians(20), math.radians(30)]


def test_home_and_neutral_are_inside(platform: Platform) -> None:
    rep = evaluate(platform, [[0, 0, 0, 0, 0, 0], [0, 0, 0.1, 0, 0, 0]])
    assert rep.ok.all()
    assert violations(rep) == []
    assert rep.stroke_m[0] == pytest.approx([0.0] * 6, abs=1e-12)


def test_paper_test1_end_pose_overruns_leg3(platform: Platform) -> None:
    found = violations(evaluate(platform, TEST1_END))
    stroke = [v for v in found if v.quantity == "stroke_max"]
    assert [v.leg for v in stroke] == [3]
    assert 0.197 < stroke[0].value < 0.203
    assert stroke[0].limit == pytest.approx(0.190)
    assert stroke[0].margin == pytest.approx(0.190 - stroke[0].value, abs=1e-8)
    assert "leg 3 stroke_max" in stroke[0].describe()


def test_paper_euler_order_pulls_a_leg_below_retracted(config: Config) -> None:
    pl = Platform.from_config(config.replace("geometry", euler="xyz"))
    found = violations(evaluate(pl, TEST1_END))
    kinds = {(v.leg, v.quantity) for v in found}
    assert (6, "stroke_min") in kinds
    assert (3, "stroke_max") in kinds


def test_vectorized_equals_per_pose(platform: Platform) -> None:
    rng = np.random.default_rng(4)
    q = rng.uniform(-0.3, 0.3, (300, 6))
    q[:, 2] = rng.uniform(-0.05, 0.25, 300)
    rep = evaluate(platform, q)
    for i in range(0, 300, 7):
        one = evaluate(platform, q[i])
        assert one.ok[0] == rep.ok[i]
        assert np.allclose(one.stroke_m[0], rep.stroke_m[i])
        assert np.allclose(one.base_cone_deg[0], rep.base_cone_deg[i])
    assert 0 < rep.ok.sum() < 300  # the sample has both kinds
    assert {v.index for v in violations(rep)} == set(np.flatnonzero(~rep.ok))


def test_cone_limit(config: Config) -> None:
    pl = Platform.from_config(config.replace("geometry", platform_cone_deg=10.0))
    found = violations(evaluate(pl, [0, 0, 0.1, 0, 0, math.radians(30)]))
    assert found and all(v.quantity == "platform_cone" for v in found)
    assert all(v.value > 10.0 for v in found)


def test_condition_number_grows_towards_singularity(platform: Platform) -> None:
    # Yawing the top towards 90° makes the legs nearly parallel to the top: singular.
    conds = evaluate(platform, [[0, 0, 0.1, 0, 0, a] for a in (0.0, 0.6, 1.0, 1.4)]).condition
    assert np.all(np.diff(conds) > 0)


def test_require_reachable(platform: Platform) -> None:
    require_reachable(platform, [0, 0, 0.1, 0, 0, 0])
    with pytest.raises(WorkspaceError, match="leg 3 stroke_max"):
        require_reachable(platform, TEST1_END)
