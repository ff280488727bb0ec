"""[mavlink] and [cueing] sections, and the cueing presets a profile name stands for.

A *preset* is a table of the [cueing] keys that differ from the base section
(``CueingParams`` keys, a partial per-axis table such as ``roll = { gain = 0.5 }``
changing only what it names) plus an optional ``ground`` table: the keys that
differ while the vehicle is on the ground. The shipped presets are
``BUILTIN_TOML`` below (repeated, commented, in ``hil/default.toml``); a user's
``[cueing.presets.NAME]`` tables add to them, and one with a shipped name replaces
it. :func:`resolve` turns (config, profile name, ``--cueing`` mode) into a
:class:`CueProfile`: the air settings = base ⊕ preset ⊕ mode, and the ground
settings = air ⊕ ``[cueing.ground]`` ⊕ the preset's ``ground`` (None when they
change nothing). Loading ``[cueing]`` resolves every preset once, so a bad one is
refused with the config.

The defaults of both sections are repeated in ``hil/default.toml``; a test keeps
the two identical. docs/mavlink.md explains every key and its reference.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import typing
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from hil.configbase import build_section, in_range, positive, require
from hil.errors import ConfigError, InputError


@dataclass(frozen=True)
class MavlinkConfig:
    SECTION: ClassVar[str] = "mavlink"
    # Loopback only by default: whoever reaches this port moves a machine.
    connection: str = "udpin:127.0.0.1:14550"
    loss_timeout_s: float = 0.5
    fade_out_s: float = 1.0
    fade_in_s: float = 2.0
    heartbeat_period_s: float = 1.0
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    system_id: int = 250
    # Upper bound on datagrams read per poll, so a flooding sender cannot
    # starve the control loop; the newest sample still wins.
    max_reads_per_poll: int = 2000
    # Of those, the locked source's newest this many per kind of datagram, and of
    # the rest the newest up to max_decode_per_poll in all, are decoded
    # (hil.mavlink.triage); the others are superseded, never decoded or used.
    max_decode_per_kind: int = 64
    max_decode_per_poll: int = 256
    # Seconds one poll may spend reading and decoding: past it the rest waits in the
    # socket and only the newest of each of the vehicle's kinds is decoded, so a flood
    # costs a tick about this much, not the whole tick (docs/mavlink.md, "Feed health").
    poll_budget_s: float = 0.00025
    # Ask the vehicle for its motion messages as a ground station does
    # (hil.mavlink.streams): SET_MESSAGE_INTERVAL per message, REQUEST_DATA_STREAM
    # where that is unknown or unanswered; our HEARTBEAT then says MAV_TYPE_GCS.
    stream_request: bool = True
    stream_rate_hz: float = 50.0
    # Comma-separated MAVLink message names (a TOML string, not a list).
    stream_messages: str = ("ATTITUDE,ATTITUDE_QUATERNION,HIGHRES_IMU,SCALED_IMU,SCALED_IMU2,"
                            "RAW_IMU,HIL_STATE_QUATERNION,AHRS2,LOCAL_POSITION_NED,SIM_STATE")
    # Not motion: the boot time that tells a reboot, the landed state.
    stream_slow_messages: str = "SYSTEM_TIME,EXTENDED_SYS_STATE"
    stream_slow_rate_hz: float = 1.0
    stream_ack_timeout_s: float = 0.5
    stream_tries: int = 3
    # The locked vehicle's HEARTBEAT back after this long a silence: it rebooted, ask again.
    vehicle_timeout_s: float = 2.5
    # No heartbeat, or heartbeats and no motion, for this long: named once in one line.
    silent_after_s: float = 3.0
    # tcp: the wait before each reconnect doubles from min to max.
    tcp_reconnect_min_s: float = 0.25
    tcp_reconnect_max_s: float = 2.0

    def __post_init__(self) -> None:
        require(bool(self.connection.strip()), self, "connection", "must not be empty")
        positive(self, "loss_timeout_s")
        positive(self, "fade_out_s")
        positive(self, "fade_in_s")
        positive(self, "heartbeat_period_s")
        in_range(self, "component_id", 1, 255)
        in_range(self, "system_id", 1, 255)
        in_range(self, "max_reads_per_poll", 1, 1_000_000)
        in_range(self, "max_decode_per_kind", 1, 1_000_000)
        in_range(self, "max_decode_per_poll", 1, 1_000_000)
        # Above 50 ms it would be a stall of its own (the run loop's limit is 100 ms).
        in_range(self, "poll_budget_s", 0.0, 0.05, open_lo=True)
        in_range(self, "stream_rate_hz", 0.01, 1000.0)
        in_range(self, "stream_slow_rate_hz", 0.01, 1000.0)
        for key in ("stream_messages", "stream_slow_messages"):
            names = [n.strip() for n in getattr(self, key).split(",") if n.strip()]
            require(all(n.replace("_", "").isalnum() for n in names)
                    and (bool(names) or key == "stream_slow_messages"), self, key,
                    "must be MAVLink message names separated by commas")
        positive(self, "stream_ack_timeout_s")
        in_range(self, "stream_tries", 1, 100)
        positive(self, "vehicle_timeout_s")
        positive(self, "silent_after_s")
        positive(self, "tcp_reconnect_min_s")
        in_range(self, "tcp_reconnect_max_s", self.tcp_reconnect_min_s, 3600.0)


CueingMode = Literal["washout", "attitude"]
CUEING_MODES: tuple[str, ...] = typing.get_args(CueingMode)
# The platform's axes in pose order (x, y, z, roll, pitch, yaw; base frame, FLU).
AXES: tuple[str, ...] = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return Table(value)
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


class Table(Mapping[str, Any]):
    """A TOML table, frozen: read-only and hashable like the rest of a config (nested
    tables and arrays are frozen too). Compares equal to a dict with the same items."""

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any] | None = None) -> None:
        self._data = {str(k): _freeze(v) for k, v in (data or {}).items()}

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._data.items())))

    def __repr__(self) -> str:
        return f"Table({self._data!r})"


@dataclass(frozen=True)
class TranslationAxis:
    """One translation axis of the cue's output, applied after the channel (docs/mavlink.md)."""

    SECTION: ClassVar[str] = "cueing.axis"
    # Multiplies this axis's offset from neutral (after translational_scale).
    gain: float = 1.0
    # -1 mirrors the axis.
    sign: int = 1
    # Largest offset from neutral; its last tenth is a rounded knee, so the target's
    # velocity has no step there. 0.2 m is beyond anything the default washout asks
    # (11.6 cm), so by default it never acts.
    limit_m: float = 0.2
    # False: a sustained acceleration holds an offset (a/ωn²) instead of returning.
    washout: bool = True

    def __post_init__(self) -> None:
        in_range(self, "gain", 0.0, 2.0)
        require(type(self.sign) is int and self.sign in (1, -1), self, "sign", "must be 1 or -1")
        in_range(self, "limit_m", 0.0, 1.0, open_lo=True)


@dataclass(frozen=True)
class RotationAxis:
    """One rotation axis of the cue's output, applied after the channel (docs/mavlink.md)."""

    SECTION: ClassVar[str] = "cueing.axis"
    gain: float = 1.0
    sign: int = 1
    # Beyond the default washout's reach (21° rotational channel + 12° tilt).
    limit_deg: float = 45.0
    # False: the rotational channel integrates the rate without the high-pass, so a
    # held bank or a steady turn holds (up to the limit) instead of returning.
    washout: bool = True

    def __post_init__(self) -> None:
        in_range(self, "gain", 0.0, 2.0)
        require(type(self.sign) is int and self.sign in (1, -1), self, "sign", "must be 1 or -1")
        in_range(self, "limit_deg", 0.0, 180.0, open_lo=True)


# One class per axis only so that an error names the axis (cueing.roll.sign = 2: ...).
@dataclass(frozen=True)
class SurgeAxis(TranslationAxis):
    SECTION: ClassVar[str] = "cueing.surge"


@dataclass(frozen=True)
class SwayAxis(TranslationAxis):
    SECTION: ClassVar[str] = "cueing.sway"


@dataclass(frozen=True)
class HeaveAxis(TranslationAxis):
    SECTION: ClassVar[str] = "cueing.heave"


@dataclass(frozen=True)
class RollAxis(RotationAxis):
    SECTION: ClassVar[str] = "cueing.roll"


@dataclass(frozen=True)
class PitchAxis(RotationAxis):
    SECTION: ClassVar[str] = "cueing.pitch"


@dataclass(frozen=True)
class YawAxis(RotationAxis):
    SECTION: ClassVar[str] = "cueing.yaw"


@dataclass(frozen=True)
class CueingParams:
    """What one cue runs on: the mode, classical washout's filters (Reid & Nahon) and
    each output axis. Angles in degrees, frequencies in rad/s. A preset changes some of
    these (hil.mavlink.cueprofile)."""

    SECTION: ClassVar[str] = "cueing"
    # washout: classical washout; attitude: the vehicle's roll, pitch and yaw (from
    # the start) one to one, translation at neutral (an autopilot on the platform).
    mode: CueingMode = "washout"
    translational_scale: float = 0.5
    # Applied to the scaled, gravity-free acceleration. 0.5 m/s² keeps a
    # sustained step inside about 6 cm with the filter below.
    translational_limit_m_s2: float = 0.5
    translational_hp_omega_rad_s: float = 2.5
    translational_hp_zeta: float = 1.0
    translational_hp_break_rad_s: float = 0.25
    rotational_scale: float = 0.5
    # Applied to the scaled body rate; bounds the rotational channel's excursion.
    rotational_limit_rad_s: float = 0.5
    rotational_hp_omega_rad_s: float = 1.0
    rotational_hp_zeta: float = 1.0
    tilt_lp_omega_rad_s: float = 2.0
    tilt_lp_zeta: float = 1.0
    tilt_rate_limit_deg_s: float = 3.0
    tilt_max_deg: float = 12.0
    surge: SurgeAxis = SurgeAxis()
    sway: SwayAxis = SwayAxis()
    heave: HeaveAxis = HeaveAxis()
    roll: RollAxis = RollAxis()
    pitch: PitchAxis = PitchAxis()
    yaw: YawAxis = YawAxis()
    # Ground and air settings are blended over this when the vehicle lands or takes
    # off, so the switch puts no step in the pose.
    ground_blend_s: float = 1.0

    def __post_init__(self) -> None:
        require(self.mode in CUEING_MODES, self, "mode", f"must be one of {', '.join(CUEING_MODES)}")
        in_range(self, "translational_scale", 0.0, 1.0)
        positive(self, "translational_limit_m_s2")
        positive(self, "translational_hp_omega_rad_s")
        positive(self, "translational_hp_zeta")
        positive(self, "translational_hp_break_rad_s")
        in_range(self, "rotational_scale", 0.0, 1.0)
        positive(self, "rotational_limit_rad_s")
        positive(self, "rotational_hp_omega_rad_s")
        positive(self, "rotational_hp_zeta")
        positive(self, "tilt_lp_omega_rad_s")
        positive(self, "tilt_lp_zeta")
        positive(self, "tilt_rate_limit_deg_s")
        in_range(self, "tilt_max_deg", 0.0, 45.0)
        in_range(self, "ground_blend_s", 0.0, 60.0, open_lo=True)

    def axes(self) -> tuple[TranslationAxis | RotationAxis, ...]:
        """surge, sway, heave, roll, pitch, yaw."""
        return (self.surge, self.sway, self.heave, self.roll, self.pitch, self.yaw)


@dataclass(frozen=True)
class CueingConfig(CueingParams):
    """[cueing]: the base settings, the profile to run and the user's own presets.

    Which preset runs and how presets, ``ground`` tables and ``--cueing`` combine is
    ``resolve`` below; docs/mavlink.md, "Cueing profiles".
    """

    # A shipped preset (gentle, default, aggressive, attitude) or one of ``presets``;
    # `follow --profile` overrides it. "default" is these keys unchanged.
    profile: str = "default"
    # Keys that differ while the vehicle is on the ground (EXTENDED_SYS_STATE).
    ground: Mapping[str, Any] = field(default_factory=Table)
    # Your own presets, name → table of the keys that differ ([cueing.presets.NAME]).
    presets: Mapping[str, Any] = field(default_factory=Table)

    def __post_init__(self) -> None:
        super().__post_init__()
        for key in ("ground", "presets"):
            value = getattr(self, key)
            if not isinstance(value, Mapping):
                raise ConfigError(f"cueing.{key} = {value!r}: must be a table")
            object.__setattr__(self, key, Table(value))
        validate(self)


# --- presets: which settings a profile name stands for --------------------------------------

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
