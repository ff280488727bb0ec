"""The platform's configuration: frozen, validated sections loaded from TOML.

``load_config(None)`` gives the shipped defaults (``hil/default.toml``, the
paper's platform); ``load_config(path)`` reads a user file in which every
section and key is optional and unknown keys are refused.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar, Literal

from hil.configbase import build_section, in_range, non_negative, positive, require
from hil.errors import ConfigError

EulerOrder = Literal["zyx", "xyz"]


@dataclass(frozen=True)
class GeometryConfig:
    """Anchor layout and joint limits.

    Legs 2k and 2k+1 (0-based) share base pair k; legs 2k+1 and 2k+2 share a
    platform pair, so each leg crosses to the neighbouring pair (docs/geometry.md).
    """

    SECTION: ClassVar[str] = "geometry"
    base_radius_m: float = 0.200
    platform_radius_m: float = 0.200
    half_angle_deg: float = 12.0
    base_pair_centres_deg: tuple[float, float, float] = (210.0, 90.0, 330.0)
    platform_pair_centres_deg: tuple[float, float, float] = (270.0, 150.0, 30.0)
    home_height_m: float = 0.2575
    neutral_z_m: float = 0.100
    base_cone_deg: float = 45.0
    platform_cone_deg: float = 45.0
    max_condition: float = 40.0
    euler: EulerOrder = "zyx"

    def __post_init__(self) -> None:
        positive(self, "base_radius_m")
        positive(self, "platform_radius_m")
        in_range(self, "half_angle_deg", 0.0, 60.0, open_lo=True, open_hi=True)
        in_range(self, "base_pair_centres_deg", -360.0, 360.0)
        in_range(self, "platform_pair_centres_deg", -360.0, 360.0)
        positive(self, "home_height_m")
        # Above home (the retracted end), and whether the stroke reaches it is
        # checked with the actuator in Platform.from_sections.
        in_range(self, "neutral_z_m", 0.0, 10.0)
        in_range(self, "base_cone_deg", 0.0, 90.0, open_lo=True, open_hi=True)
        in_range(self, "platform_cone_deg", 0.0, 90.0, open_lo=True, open_hi=True)
        in_range(self, "max_condition", 1.0, 1e9, open_lo=True)
        require(self.euler in ("zyx", "xyz"), self, "euler", "must be 'zyx' or 'xyz'")


@dataclass(frozen=True)
class ActuatorConfig:
    """One lead-screw actuator: stroke from the retracted home, screw, limits, leg masses.

    The cylinder turns with the leg about the base joint, its centre of mass
    ``cylinder_com_m`` from that joint; the rod slides in it, its centre of mass
    ``rod_com_m`` from the platform joint. Both are used by statics and the twin.
    """

    SECTION: ClassVar[str] = "actuator"
    stroke_m: float = 0.190
    lead_m: float = 0.005
    max_speed_m_s: float = 0.100
    max_force_n: float = 250.0
    end_margin_m: float = 0.001
    time_constant_s: float = 0.010
    cylinder_mass_kg: float = 0.0
    cylinder_com_m: float = 0.08
    rod_mass_kg: float = 0.0
    rod_com_m: float = 0.08

    def __post_init__(self) -> None:
        positive(self, "stroke_m")
        positive(self, "lead_m")
        positive(self, "max_speed_m_s")
        positive(self, "max_force_n")
        non_negative(self, "end_margin_m")
        require(self.end_margin_m < self.stroke_m / 2, self, "end_margin_m", "must be < stroke_m/2")
        positive(self, "time_constant_s")
        non_negative(self, "cylinder_mass_kg")
        non_negative(self, "cylinder_com_m")
        non_negative(self, "rod_mass_kg")
        non_negative(self, "rod_com_m")


@dataclass(frozen=True)
class PayloadConfig:
    """What the platform carries: the top plate and a payload at an offset (platform frame)."""

    SECTION: ClassVar[str] = "payload"
    platform_mass_kg: float = 14.0
    payload_mass_kg: float = 20.0
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        positive(self, "platform_mass_kg")
        in_range(self, "payload_mass_kg", 0.0, 1000.0)
        in_range(self, "com_offset_m", -1.0, 1.0)
        in_range(self, "gravity_m_s2", 0.0, 100.0)

    @property
    def total_mass_kg(self) -> float:
        return self.platform_mass_kg + self.payload_mass_kg


@dataclass(frozen=True)
class PwmConfig:
    """The servo command: a pulse every period, its width spanning the stroke."""

    SECTION: ClassVar[str] = "pwm"
    frequency_hz: float = 50.0
    min_pulse_us: float = 1000.0
    max_pulse_us: float = 2000.0

    def __post_init__(self) -> None:
        in_range(self, "frequency_hz", 1.0, 1000.0)
        in_range(self, "min_pulse_us", 0.0, 1e6, open_lo=True)
        require(self.max_pulse_us > self.min_pulse_us, self, "max_pulse_us", "must be > min_pulse_us")
        require(
            self.max_pulse_us < 1e6 / self.frequency_hz,
            self,
            "max_pulse_us",
            "must be shorter than the PWM period 1/frequency_hz",
        )


@dataclass(frozen=True)
class SchedulerConfig:
    SECTION: ClassVar[str] = "scheduler"
    rate_hz: float = 50.0
    max_skip: int = 1000
    warn_interval_s: float = 1.0
    # A stall longer than this (the process starved, a blocked call) ends the run: the legs
    # held still meanwhile, and the next setpoint on the timeline would be a jump.
    max_stall_s: float = 0.1

    def __post_init__(self) -> None:
        in_range(self, "rate_hz", 1.0, 1000.0)
        in_range(self, "max_skip", 0, 1_000_000)
        positive(self, "warn_interval_s")
        positive(self, "max_stall_s")


def _sections() -> dict[str, type[Any]]:
    # Sections owned by other packages are imported here, not at module level of
    # those packages, so importing a section never pulls in heavy dependencies.
    from hil.canmaster.config import CanConfig
    from hil.mavlink.config import CueingConfig, MavlinkConfig
    from sim.config import SimConfig
    from trajectories.limits import PlannerConfig
    from trajectories.spiral import SpiralParams

    return {
        "geometry": GeometryConfig,
        "actuator": ActuatorConfig,
        "payload": PayloadConfig,
        "pwm": PwmConfig,
        "scheduler": SchedulerConfig,
        "planner": PlannerConfig,
        "spiral": SpiralParams,
        "can": CanConfig,
        "sim": SimConfig,
        "mavlink": MavlinkConfig,
        "cueing": CueingConfig,
    }


def _default(section: str) -> Any:
    return _sections()[section]()


@dataclass(frozen=True)
class Config:
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    pwm: PwmConfig = field(default_factory=PwmConfig)
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    # Typed as Any so this module need not import the owning packages at load time.
    planner: Any = field(default_factory=lambda: _default("planner"))
    spiral: Any = field(default_factory=lambda: _default("spiral"))
    can: Any = field(default_factory=lambda: _default("can"))
    sim: Any = field(default_factory=lambda: _default("sim"))
    mavlink: Any = field(default_factory=lambda: _default("mavlink"))
    cueing: Any = field(default_factory=lambda: _default("cueing"))

    def replace(self, section: str, **changes: Any) -> Config:
        """A copy with some keys of one section changed (validated again)."""
        if section not in _sections():
            raise ConfigError(f"unknown section [{section}]; allowed: {', '.join(_sections())}")
        current = getattr(self, section)
        data = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        data.update(changes)
        return dataclasses.replace(self, **{section: build_section(type(current), data)})


def config_from_mapping(data: dict[str, Any]) -> Config:
    sections = _sections()
    unknown = sorted(set(data) - set(sections))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}]; allowed: {', '.join(sections)}")
    built = {name: build_section(cls, data[name]) for name, cls in sections.items() if name in data}
    return Config(**built)


def default_config_text() -> str:
    return resources.files("hil").joinpath("default.toml").read_text(encoding="utf-8")


def load_config(path: str | Path | None = None) -> Config:
    """Load a config file, or the shipped default when ``path`` is None."""
    if path is None:
        text, name = default_config_text(), "default.toml"
    else:
        p = Path(path)
        try:
            text, name = p.read_text(encoding="utf-8"), str(p)
        except OSError as exc:
            raise ConfigError(f"cannot read config {p}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{p}: not a text file (config files are UTF-8 TOML)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: not valid TOML: {exc}") from None
    return config_from_mapping(data)
