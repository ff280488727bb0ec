from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from hil.config import Config, default_config_text
from hil.errors import ConfigError
from hil.geometry import Platform
from trajectories.leg_limits import derive_limits, leg_rates, worst_combined_leg_speed
from trajectories.limits import PlannerConfig


def test_default_toml_planner_section_equals_dataclass() -> None:
    data = tomllib.loads(default_config_text())["planner"]
    defaults = PlannerConfig()
    assert set(data) == {f.name for f in dataclasses.fields(PlannerConfig)}
    for key, value in data.items():
        got = getattr(defaults, key)
        assert (tuple(value) if isinstance(value, list) else value) == got, key


def test_defaults_are_the_derived_limits_rounded_down(config: Config, platform: Platform) -> None:
    derived = derive_limits(platform, config.actuator).as_config()
    defaults = PlannerConfig()
    for key in ("max_velocity", "max_acceleration", "max_jerk"):
        d = np.asarray(getattr(derived, key))
        c = np.asarray(getattr(defaults, key))
        assert (c <= d * (1 + 1e-12)).all(), key
        assert (c >= 0.95 * d).all(), key
    for key in ("max_leg_speed_m_s", "max_leg_acceleration_m_s2", "max_leg_jerk_m_s3"):
        assert getattr(defaults, key) == pytest.approx(getattr(derived, key))


def test_single_coordinate_at_its_limit_stays_under_actuator_speed(
    config: Config, platform: Platform
) -> None:
    rows = leg_rates(platform, config.planner)
    top = config.actuator.max_speed_m_s
    for row in rows:
        assert 0.85 * top <= row.leg_speed_m_s <= 0.9 * top + 1e-12, row
    # Several at once can overload a leg: which is why pre-flight checks leg speed.
    _, combined = worst_combined_leg_speed(platform, config.planner)
    assert combined > top


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_limit_not_positive_is_refused_naming_the_key(config: Config, bad: float) -> None:
    with pytest.raises(ConfigError, match=r"planner\.max_linear_jerk_m_s3"):
        config.replace("planner", max_linear_jerk_m_s3=(1.0, bad, 1.0))
    with pytest.raises(ConfigError, match=r"planner\.max_leg_speed_m_s"):
        config.replace("planner", max_leg_speed_m_s=bad)
