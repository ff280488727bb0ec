"""Cueing profiles: named presets over [cueing], and the ground/air switch.

A *preset* is a table of the [cueing] keys that differ from the base section
(``CueingParams`` keys, a partial per-axis table such as ``roll = { gain = 0.5 }``
changing only what it names) plus an optional ``ground`` table: the keys that
differ while the vehicle is on the ground. The shipped presets are
``BUILTIN_TOML`` below (repeated, commented, in ``hil/default.toml``); a user's
``[cueing.presets.NAME]`` tables add to them, and one with a shipped name replaces
it. ``default`` is the base section unchanged, i.e. the washout as it was before
profiles.

:func:`resolve` turns (config, profile name, ``--cueing`` mode) into a
:class:`CueProfile`: the air settings = base ⊕ preset ⊕ mode, and the ground
settings = air ⊕ ``[cueing.ground]`` ⊕ the preset's ``ground`` (None when they
change nothing). :class:`ProfiledCue` runs one core (washout or attitude) per
setting on every sample and blends them by the vehicle's landed state; pure, like
the cores.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hil.configbase import build_section
from hil.errors import ConfigError, InputError
from hil.mavlink.attitude import AttitudeCue
from hil.mavlink.config import AXES, CUEING_MODES, CueingConfig, CueingParams, Table
from hil.mavlink.fade import Fade
from hil.mavlink.frames import VehicleSample
from hil.mavlink.washout import Array, CueOutput, Washout

# The shipped presets. Each names only what differs from [cueing]; see
# docs/mavlink.md, "Cueing profiles", for what each is for.
BUILTIN_TOML = """\
[cueing.presets.gentle]
translational_scale = 0.3
translational_limit_m_s2 = 0.3
rotational_scale = 0.3
rotational_limit_rad_s = 0.3
tilt_rate_limit_deg_s = 2.0
tilt_max_deg = 8.0

[cueing.presets.gentle.ground]
tilt_max_deg = 0.0

[cueing.presets.default]

[cueing.presets.aggressive]
translational_scale = 0.8
translational_limit_m_s2 = 0.8
rotational_scale = 0.8
rotational_limit_rad_s = 0.7
tilt_rate_limit_deg_s = 4.0
tilt_max_deg = 15.0
surge = { limit_m = 0.15 }
sway = { limit_m = 0.15 }
heave = { limit_m = 0.08 }
roll = { limit_deg = 25.0 }
pitch = { limit_deg = 25.0 }

[cueing.presets.aggressive.ground]
translational_scale = 1.0
tilt_max_deg = 5.0

[cueing.presets.attitude]
mode = "attitude"
roll = { limit_deg = 25.0 }
pitch = { limit_deg = 25.0 }
yaw = { limit_deg = 10.0 }
"""
BUILTIN: Table = Table(tomllib.loads(BUILTIN_TOML)["cueing"]["presets"])

PARAM_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CueingParams))
PRESET_KEYS: frozenset[str] = frozenset(PARAM_KEYS) | {"ground"}
# On the ground the cue changes its gains, not what it is nor how it blends.
GROUND_KEYS: frozenset[str] = frozenset(PARAM_KEYS) - {"mode", "ground_blend_s"}
# Names a shell and a TOML bare key both take as they are.
_NAME = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class CueProfile:
    """A resolved profile: its name, the settings in the air, and on the ground (or None)."""

    name: str
    air: CueingParams
    ground: CueingParams | None = None

    @property
    def mode(self) -> str:
        return self.air.mode

    @property
    def blend_s(self) -> float:
        return self.air.ground_blend_s


def preset_names(cfg: CueingConfig) -> tuple[str, ...]:
    """The shipped presets in their order, then the user's new ones."""
    return tuple(BUILTIN) + tuple(n for n in cfg.presets if n not in BUILTIN)


def _rebase(message: str, where: str) -> str:
    """A section-level error re-addressed to the table it came from."""
    if message.startswith("[cueing"):
        return "[" + where + message[len("[cueing"):]
    if message.startswith("cueing"):
        return where + message[len("cueing"):]
    return f"{where}: {message}"


def _params_data(p: CueingParams) -> dict[str, Any]:
    return {k: getattr(p, k) for k in PARAM_KEYS}


def _overlay(base: dict[str, Any], table: Any, where: str,
             allowed: Collection[str]) -> dict[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} = {table!r}: must be a table")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"[{where}] unknown key {unknown[0]!r}; "
                          f"allowed keys: {', '.join(sorted(allowed))}")
    out = dict(base)
    for key, value in table.items():
        if key in AXES and isinstance(value, Mapping):
            # A partial axis table changes only what it names.
            old = out[key]
            old_data = (dataclasses.asdict(old) if dataclasses.is_dataclass(old)
                        and not isinstance(old, type) else dict(old))
            out[key] = {**old_data, **value}
        else:
            out[key] = value
    return out


def _build(data: dict[str, Any], where: str) -> CueingParams:
    try:
        return build_section(CueingParams, data)
    except ConfigError as exc:
        raise ConfigError(_rebase(str(exc), where)) from None


def resolve(cfg: CueingConfig, profile: str | None = None, mode: str | None = None) -> CueProfile:
    """The settings of ``profile`` (default: ``cfg.profile``), in ``mode`` if given.

    ``mode`` (``follow --cueing``) overrides the preset's own: ``--profile attitude``
    alone runs the attitude mode, ``--profile gentle --cueing attitude`` runs it with
    gentle's other keys.
    """
    name = cfg.profile if profile is None else profile
    names = preset_names(cfg)
    if name not in names:
        raise InputError(f"unknown cueing profile {name!r}; known: {', '.join(names)}")
    if mode is not None and mode not in CUEING_MODES:
        raise InputError(f"unknown cueing mode {mode!r}; known: {', '.join(CUEING_MODES)}")
    table = cfg.presets[name] if name in cfg.presets else BUILTIN[name]
    where = f"cueing.presets.{name}"
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} = {table!r}: must be a table")
    air_table = {k: v for k, v in table.items() if k != "ground"}
    data = _overlay(_params_data(cfg), air_table, where, PRESET_KEYS)
    if mode is not None:
        data["mode"] = mode
    air = _build(data, where)
    ground = air
    for extra, at in ((cfg.ground, "cueing.ground"), (table.get("ground", Table()), where + ".ground")):
        if isinstance(extra, Mapping) and not extra:
            continue
        ground = _build(_overlay(_params_data(ground), extra, at, GROUND_KEYS), at)
    return CueProfile(name, air, None if ground == air else ground)


def validate(cfg: CueingConfig) -> None:
    """Every preset and ground table resolves; ``profile`` names one. ConfigError otherwise."""
    for name in cfg.presets:
        if not _NAME.fullmatch(name):
            raise ConfigError(f"cueing.presets.{name!r}: a preset name is letters, digits, "
                              "'-' and '_'")
    names = preset_names(cfg)
    for name in names:
        resolve(cfg, name)
    if cfg.profile not in names:
        raise ConfigError(f"cueing.profile = {cfg.profile!r}: must be one of {', '.join(names)}")


# --- running a profile ---------------------------------------------------------------------


class CueCore(Protocol):
    """What a cue computes from a sample: washout (hil.mavlink.washout) or attitude."""

    dof: int
    neutral: Array
    last: CueOutput

    def step(self, sample: VehicleSample, dt_s: float) -> CueOutput: ...

    def reset(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


def make_core(params: CueingParams, neutral: Array | tuple[float, ...], *, dof: int = 6,
              reach: Any = None) -> CueCore:
    """The core for ``params.mode``; ``reach`` (hil.mavlink.attitude.Reach) bounds attitude."""
    if params.mode == "attitude":
        return AttitudeCue(params, neutral, reach=reach)
    return Washout(params, neutral, dof=dof)


class ProfiledCue:
    """A profile's cue: the air core, and where the profile has one the ground core,
    both stepped on every sample and blended by ``sample.landed``.

    The blend weight (0 in the air, 1 on the ground) follows a smoothstep over
    ``ground_blend_s`` (:class:`~hil.mavlink.fade.Fade`), and the output's velocity
    and acceleration include its derivatives, so a landing or a take-off puts no
    step in the pose or its velocity. ``landed`` None (no EXTENDED_SYS_STATE) is
    the air. After a reset the first sample starts at its own setting (the cue
    fades in from neutral anyway). Without a ground core the air core's output is
    passed on untouched.
    """

    def __init__(self, profile: CueProfile, neutral: Array | tuple[float, ...], *, dof: int = 6,
                 reach: Any = None) -> None:
        self.profile = profile
        self.air = make_core(profile.air, neutral, dof=dof, reach=reach)
        self.ground = (None if profile.ground is None
                       else make_core(profile.ground, neutral, dof=dof, reach=reach))
        self.dof = self.air.dof
        self.neutral = self.air.neutral
        self.blend = Fade(profile.blend_s, profile.blend_s)
        self.time_s = {"ground": 0.0, "air": 0.0, "unknown": 0.0}
        self.switches = 0
        self._on_ground: bool | None = None
        self.reset()

    def reset(self) -> None:
        self.air.reset()
        if self.ground is not None:
            self.ground.reset()
        self._fresh = True
        self.last = CueOutput(self.neutral.copy(), np.zeros(6), np.zeros(6))

    @property
    def ground_weight(self) -> float:
        """0: the air settings, 1: the ground's, between: blending."""
        return self.blend.weight if self.ground is not None else 0.0

    def step(self, sample: VehicleSample, dt_s: float) -> CueOutput:
        landed = sample.landed
        self.time_s["unknown" if landed is None else "ground" if landed else "air"] += dt_s
        on_ground = landed is True
        if self._on_ground is not None and on_ground != self._on_ground:
            self.switches += 1
        self._on_ground = on_ground
        air = self.air.step(sample, dt_s)
        if self.ground is None:
            self.last = air
            return air
        if self._fresh:
            self.blend.phase = 1.0 if on_ground else 0.0
        self._fresh = False
        gnd = self.ground.step(sample, dt_s)
        w, dw, ddw = self.blend.update(on_ground, dt_s)
        if w == 0.0 and dw == 0.0:
            out = air
        elif w == 1.0 and dw == 0.0:
            out = gnd
        else:
            dp, dv, da = gnd.pose - air.pose, gnd.vel - air.vel, gnd.acc - air.acc
            out = CueOutput(air.pose + w * dp, air.vel + w * dv + dw * dp,
                            air.acc + w * da + 2.0 * dw * dv + ddw * dp)
        self.last = out
        return out

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "profile": self.profile.name,
            "mode": self.profile.mode,
            "ground_settings": self.ground is not None,
            "time_on_ground_s": round(self.time_s["ground"], 3),
            "time_in_air_s": round(self.time_s["air"], 3),
            "time_landed_unknown_s": round(self.time_s["unknown"], 3),
            "ground_air_switches": self.switches,
        }
        s.update(self.air.summary())
        if self.ground is not None:
            s["ground_cue"] = self.ground.summary()
        return s
