"""[mavlink] and [cueing] sections.

The defaults of both sections are repeated in ``hil/default.toml``; a test keeps
the two identical. docs/mavlink.md explains every key and its reference.
"""

from __future__ import annotations

import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from hil.configbase import in_range, positive, require
from hil.errors import ConfigError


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
    ``hil.mavlink.cueprofile.resolve``; docs/mavlink.md, "Cueing profiles".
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
        # Imported here: cueprofile builds on this module.
        from hil.mavlink.cueprofile import validate

        validate(self)
