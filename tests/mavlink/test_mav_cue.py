"""Feed lost → ease to neutral and hold; feed back → fade in. And the config's defaults."""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.mavlink.coords import G0_M_S2
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.fade import Fade
from hil.mavlink.mavconfig import CueingConfig, MavlinkConfig

NEUTRAL = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
DT = 0.02
# A sustained bank-like input: tilt, rotation and translation all move.
PUSH = VehicleSample(0.0, (0.0, 0.0, 0.0), (0.2, 0.1, 0.05), (1.5, -1.0, -G0_M_S2 + 0.5), "t")


def state(cue: MotionCue) -> str:
    """Read afresh (mypy would keep an earlier assert's narrowing of ``cue.state``)."""
    return cue.state


def steps(cue: MotionCue, seconds: float, sample: VehicleSample | None, ok: bool) -> np.ndarray:
    return np.array([cue.step(sample, ok, DT).pose for _ in range(round(seconds / DT))])


@given(st.lists(st.booleans(), min_size=1, max_size=200))
def test_fade_weight_stays_in_range_and_moves_at_its_rate(pattern: list[bool]) -> None:
    fade = Fade(1.0, 2.0)
    w_prev = fade.weight
    for active in pattern:
        w, dw, _ = fade.update(active, DT)
        assert 0.0 <= w <= 1.0
        # Smoothstep's steepest slope is 1.5 / T.
        assert abs(w - w_prev) <= 1.5 * DT / (2.0 if active else 1.0) + 1e-12
        assert (dw >= 0) if active else (dw <= 0)
        w_prev = w


def test_fade_derivatives_match_finite_differences() -> None:
    fade = Fade(1.0, 2.0)
    dt = 1e-4
    out = [fade.update(True, dt) for _ in range(25000)]
    w = np.array([o[0] for o in out])
    dw = np.array([o[1] for o in out])
    assert np.allclose(np.diff(w) / dt, dw[1:], atol=1e-3)
    assert w[-1] == 1.0 and out[-1][1:] == (0.0, 0.0)


def test_waiting_for_the_first_sample_holds_neutral() -> None:
    cue = MotionCue(CueingConfig(), MavlinkConfig(), NEUTRAL)
    assert np.array_equal(steps(cue, 1.0, None, False), np.tile(NEUTRAL, (50, 1)))
    assert cue.state == "waiting"


def test_first_sample_fades_in_over_fade_in_s() -> None:
    mav = MavlinkConfig()
    cue = MotionCue(CueingConfig(), mav, NEUTRAL)
    plain = MotionCue(CueingConfig(), mav, NEUTRAL)
    faded, direct = [], []
    for _ in range(round(4.0 / DT)):
        faded.append(cue.step(PUSH, True, DT).pose - NEUTRAL)
        plain.fade.phase = 1.0  # the same washout without the fade, for reference
        direct.append(plain.step(PUSH, True, DT).pose - NEUTRAL)
    faded_a, direct_a = np.array(faded), np.array(direct)
    n = round(mav.fade_in_s / DT)
    assert np.all(np.abs(faded_a[: n - 1]) <= np.abs(direct_a[: n - 1]) + 1e-12)
    assert np.allclose(faded_a[n:], direct_a[n:], atol=1e-12)
    assert cue.state == "following" and cue.fade_ins == 1


def test_loss_eases_to_neutral_holds_and_recovery_fades_back_in() -> None:
    mav = MavlinkConfig()
    cue = MotionCue(CueingConfig(), mav, NEUTRAL)
    steps(cue, 3.0, PUSH, True)
    before = cue.step(PUSH, True, DT).pose
    assert np.abs(before - NEUTRAL).max() > 0.01

    # Lost: a smooth ease to neutral within fade_out_s, then neutral exactly.
    outs = [cue.step(None, False, DT) for _ in range(round(mav.fade_out_s / DT) + 1)]
    assert cue.state == "holding" and cue.fade_outs == 1
    dist = [np.abs(o.pose - NEUTRAL).max() for o in outs]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(dist))
    assert np.array_equal(outs[-1].pose, NEUTRAL)
    held = [cue.step(None, False, DT) for _ in range(100)]
    assert all(np.array_equal(h.pose, NEUTRAL) and not h.vel.any() and not h.acc.any()
               for h in held)
    # The ease-out's velocity is the derivative of its pose.
    pose = np.array([o.pose for o in outs])
    vel = np.array([o.vel for o in outs])
    assert np.allclose(np.diff(pose, axis=0) / DT, (vel[1:] + vel[:-1]) / 2, atol=2e-3)

    # Back: fades in from neutral (the washout restarted), following after fade_in_s.
    first = cue.step(PUSH, True, DT)
    assert state(cue) == "fading_in" and cue.fade_ins == 2
    assert np.abs(first.pose - NEUTRAL).max() < 1e-4
    steps(cue, mav.fade_in_s, PUSH, True)
    assert state(cue) == "following"
    summary = cue.summary()
    assert summary["fade_outs"] == 1 and summary["fade_ins"] == 2
    assert summary["time_s"]["holding"] == pytest.approx(100 * DT, abs=2.5 * DT)


def test_a_short_dropout_fades_partly_and_comes_back() -> None:
    cue = MotionCue(CueingConfig(), MavlinkConfig(), NEUTRAL)
    steps(cue, 3.0, PUSH, True)
    steps(cue, 0.3, None, False)
    assert cue.state == "fading_out" and 0.0 < cue.fade.weight < 1.0
    cue.step(PUSH, True, DT)
    assert state(cue) == "fading_in"


def test_three_dof_cue_has_no_translation() -> None:
    cue = MotionCue(CueingConfig(), MavlinkConfig(), NEUTRAL, dof=3)
    for ok in [True] * 200 + [False] * 60 + [True] * 100:
        out = cue.step(PUSH if ok else None, ok, DT)
        assert np.array_equal(out.pose[:3], NEUTRAL[:3]) and not out.vel[:3].any()


def test_default_toml_matches_the_dataclass_defaults() -> None:
    text = resources.files("hil").joinpath("default.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    for cls in (MavlinkConfig, CueingConfig):
        # Per-axis tables compare as the TOML tables they are written as.
        defaults = {f.name: (dataclasses.asdict(v) if dataclasses.is_dataclass(v)
                             and not isinstance(v, type) else v)
                    for f in dataclasses.fields(cls) for v in [getattr(cls(), f.name)]}
        assert data[cls.SECTION] == defaults


def test_config_refuses_bad_values() -> None:
    from hil.errors import ConfigError

    with pytest.raises(ConfigError):
        CueingConfig(tilt_rate_limit_deg_s=0.0)
    with pytest.raises(ConfigError):
        CueingConfig(translational_scale=1.5)
    with pytest.raises(ConfigError):
        MavlinkConfig(loss_timeout_s=-1.0)
    with pytest.raises(ConfigError):
        MavlinkConfig(component_id=0)
    assert math.isfinite(CueingConfig().tilt_max_deg)
