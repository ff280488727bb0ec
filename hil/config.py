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
from typing import Any, ClassVar

from hil.canmaster.canconfig import CanConfig
from hil.configbase import build_section, in_range, positive, require
from hil.errors import ConfigError
from hil.mavlink.mavconfig import CueingConfig, MavlinkConfig
from hil.platformconfig import ActuatorConfig as ActuatorConfig
from hil.platformconfig import EulerOrder as EulerOrder
from hil.platformconfig import GeometryConfig as GeometryConfig
from hil.platformconfig import PayloadConfig as PayloadConfig
from sim.simconfig import SimConfig
from trajectories.limits import PlannerConfig
from trajectories.shapes import SpiralParams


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


# Every section by its TOML name. Each is a light module of its own package: loading a
# config imports no planner, bus or simulator.
SECTIONS: dict[str, type[Any]] = {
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


@dataclass(frozen=True)
class Config:
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    pwm: PwmConfig = field(default_factory=PwmConfig)
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    spiral: SpiralParams = field(default_factory=SpiralParams)
    can: CanConfig = field(default_factory=CanConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    cueing: CueingConfig = field(default_factory=CueingConfig)

    def replace(self, section: str, **changes: Any) -> Config:
        """A copy with some keys of one section changed (validated again)."""
        if section not in SECTIONS:
            raise ConfigError(f"unknown section [{section}]; allowed: {', '.join(SECTIONS)}")
        current = getattr(self, section)
        data = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        data.update(changes)
        return dataclasses.replace(self, **{section: build_section(type(current), data)})


def config_from_mapping(data: dict[str, Any]) -> Config:
    sections = SECTIONS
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
