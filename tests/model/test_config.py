import dataclasses
from pathlib import Path

import pytest

from hil.config import Config, config_from_mapping, default_config_text, load_config
from hil.errors import ConfigError
from hil.geometry import base_anchor_angles_deg, platform_anchor_angles_deg


def test_shipped_file_is_the_dataclass_defaults() -> None:
    assert load_config() == Config()
    # and lists every key of every section, so it documents them all
    text = default_config_text()
    for section in dataclasses.fields(Config()):
        value = getattr(Config(), section.name)
        assert f"[{section.name}]" in text
        for f in dataclasses.fields(value):
            # A key unset by default (TOML has no null) is shown commented out with an example.
            line = f"\n# {f.name} =" if getattr(value, f.name) is None else f"\n{f.name} ="
            assert line in text, f"{section.name}.{f.name} missing from default.toml"


def test_paper_anchor_order(config: Config) -> None:
    assert base_anchor_angles_deg(config.geometry) == (222.0, 198.0, 102.0, 78.0, 342.0, 318.0)
    assert platform_anchor_angles_deg(config.geometry) == (258.0, 162.0, 138.0, 42.0, 18.0, 282.0)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"geometry": {"base_radius_m": -0.2}}, "geometry.base_radius_m = -0.2: must be > 0"),
        ({"geometry": {"half_angle_deg": 0.0}}, "geometry.half_angle_deg = 0.0: must be in (0, 60)"),
        ({"geometry": {"half_angle_deg": 60}}, "must be in (0, 60)"),
        ({"actuator": {"stroke_m": 0}}, "actuator.stroke_m = 0.0: must be > 0"),
        ({"geometry": {"base_radius": 0.2}}, "[geometry] unknown key 'base_radius'; allowed keys:"),
        ({"geometri": {}}, "unknown section [geometri]"),
        ({"geometry": {"base_radius_m": "big"}}, "geometry.base_radius_m = 'big': must be a number"),
        ({"geometry": {"euler": "zxy"}}, "geometry.euler = 'zxy': must be one of 'zyx', 'xyz'"),
        ({"geometry": {"base_pair_centres_deg": [1, 2]}}, "must be a list of 3 values"),
        ({"pwm": {"min_pulse_us": 2500, "max_pulse_us": 2000}}, "pwm.max_pulse_us"),
        ({"planner": {"max_linear_jerk_m_s3": [1, 0, 1]}}, "planner.max_linear_jerk_m_s3"),
        ({"can": {"node_ids": [1, 2, 3, 4, 5, 5]}}, "can.node_ids"),
        ({"geometry": {"neutral_z_m": float("nan")}}, "geometry.neutral_z_m = nan: must be finite"),
        ({"geometry": {"neutral_z_m": -0.1}}, "geometry.neutral_z_m = -0.1: must be in [0, 10]"),
    ],
)
def test_bad_values_name_the_key(data: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        config_from_mapping(data)
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg


def test_neutral_beyond_the_stroke_names_the_reachable_range() -> None:
    from hil.geometry import Platform

    with pytest.raises(ConfigError) as exc:
        Platform.from_config(config_from_mapping({"geometry": {"neutral_z_m": 0.25}}))
    msg = str(exc.value)
    assert msg.startswith("geometry.neutral_z_m = 0.25: extends the legs")
    top = float(msg.rsplit("[0, ", 1)[1].split("]")[0])
    # The bound it names is the true one: just inside builds, just outside does not.
    Platform.from_config(config_from_mapping({"geometry": {"neutral_z_m": top - 1e-4}}))
    with pytest.raises(ConfigError):
        Platform.from_config(config_from_mapping({"geometry": {"neutral_z_m": top + 1e-4}}))


def test_user_file_overrides_only_what_it_says(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[geometry]\nhome_height_m = 0.3\n[payload]\npayload_mass_kg = 5\n")
    c = load_config(p)
    assert c.geometry.home_height_m == 0.3
    assert c.payload.payload_mass_kg == 5.0
    assert c.geometry.base_radius_m == Config().geometry.base_radius_m
    assert c.actuator == Config().actuator


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[geometry\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)


def test_replace_validates(config: Config) -> None:
    assert config.replace("geometry", euler="xyz").geometry.euler == "xyz"
    with pytest.raises(ConfigError):
        config.replace("geometry", half_angle_deg=75.0)
    with pytest.raises(ConfigError, match="unknown section"):
        config.replace("nope", a=1)
