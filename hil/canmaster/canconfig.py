"""[can] section: the bus and the drives it talks to."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from hil.canmaster.units import OWN_UNITS, LegUnits
from hil.configbase import in_range, non_negative, positive, require
from hil.errors import ConfigError

Homing = Literal["absolute", "cia402"]


@dataclass(frozen=True)
class DriveEntry:
    """One leg's drive in its own units: ``[[can.drive]]``, six of them, leg 1 first.

    ``offset_counts`` is the drive's count at stroke 0 (fully retracted). With
    ``homing = "cia402"`` the drive homes at bring-up (CiA 402 mode 6) by
    ``homing_method`` and then reads ``offset_counts`` + polarity × counts_per_m ×
    ``home_stroke_m`` where it found home (0x607C is written to that).
    """

    SECTION: ClassVar[str] = "can.drive"
    node_id: int = 0
    counts_per_m: float = 1_000_000.0
    polarity: int = 1
    offset_counts: int = 0
    homing: Homing = "absolute"
    homing_method: int = 0
    home_stroke_m: float = 0.0
    homing_speed_switch_m_s: float = 0.01
    homing_speed_zero_m_s: float = 0.002
    homing_acceleration_m_s2: float = 0.1
    homing_timeout_s: float = 30.0
    dcf: str = ""  # a DCF (or EDS with values) applied to the drive first, canopen's load_configuration

    def __post_init__(self) -> None:
        require(1 <= self.node_id <= 127, self, "node_id", "must be 1..127")
        positive(self, "counts_per_m")
        require(self.polarity in (1, -1), self, "polarity", "must be +1 or -1")
        require(-(2**31) <= self.offset_counts < 2**31, self, "offset_counts", "must fit an INTEGER32")
        require(self.homing in ("absolute", "cia402"), self, "homing", "must be 'absolute' or 'cia402'")
        require(-128 <= self.homing_method <= 127, self, "homing_method", "must be -128..127 (0x6098)")
        require(self.homing != "cia402" or self.homing_method != 0, self, "homing_method",
                'must be set (0x6098, e.g. 17 or 18: a limit switch) when homing = "cia402"')
        in_range(self, "home_stroke_m", 0.0, 10.0)
        positive(self, "homing_speed_switch_m_s")
        positive(self, "homing_speed_zero_m_s")
        positive(self, "homing_acceleration_m_s2")
        positive(self, "homing_timeout_s")


@dataclass(frozen=True)
class CanConfig:
    SECTION: ClassVar[str] = "can"
    interface: str = "virtual"
    channel: str = "stewart-hil"
    bitrate: int = 1_000_000
    node_ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    heartbeat_period_s: float = 0.1
    heartbeat_timeout_s: float = 0.35
    bootup_timeout_s: float = 5.0
    sdo_timeout_s: float = 0.5
    following_error_window_m: float = 0.005
    following_error_timeout_s: float = 0.05
    max_bus_load: float = 0.70
    master_node_id: int = 127
    tpdo_timeout_periods: float = 0.8  # the wait for a SYNC's TPDOs; a node not in it is stale
    tpdo_miss_cycles: int = 3  # all stop when one node misses this many SYNCs in a row
    tpdo_miss_weight: int = 3  # the leaky counter: + this a miss, -1 an answer ...
    tpdo_leak_limit: int = 10  # ... and a stop at this
    feedback_max_age_s: float = 0.1  # or when a leg's newest feedback is older than this
    ramp_in_s: float = 0.1
    drive: tuple[DriveEntry, ...] = ()  # empty: this project's own drives (1 count = 1 um)
    state_timeout_s: float = 5.0  # per CiA 402 state or mode change (brake release, commutation)
    rpdo_timeout_periods: float = 5.0  # the drive's RPDO time-out (0x1400:5), >= 2 max_stall_s; 0 = off
    quick_stop_deceleration_m_s2: float = 2.0  # 0x6085: a leg at 0.1 m/s stops in 50 ms
    accept_unguarded_drives: bool = False  # a drive that cannot stop by itself if the master is lost
    # How far a leg's reading runs behind its command, beyond the tick itself: the drive's
    # interpolation and servo. Unset: this project's drive's model. For the tracking error only.
    drive_lag_s: float | None = None

    def __post_init__(self) -> None:
        require(len(self.node_ids) == 6, self, "node_ids", "must list six node ids, one per leg")
        require(all(1 <= n <= 127 for n in self.node_ids), self, "node_ids", "each must be 1..127")
        require(len(set(self.node_ids)) == 6, self, "node_ids", "must be distinct")
        in_range(self, "bitrate", 10_000, 1_000_000)
        positive(self, "heartbeat_period_s")
        positive(self, "heartbeat_timeout_s")
        positive(self, "bootup_timeout_s")
        positive(self, "sdo_timeout_s")
        positive(self, "following_error_window_m")
        positive(self, "following_error_timeout_s")
        in_range(self, "max_bus_load", 0.0, 1.0, open_lo=True)
        require(1 <= self.master_node_id <= 127, self, "master_node_id", "must be 1..127")
        require(self.master_node_id not in self.node_ids, self, "master_node_id",
                "must differ from every drive's node id")
        require(self.heartbeat_timeout_s > self.heartbeat_period_s, self, "heartbeat_timeout_s",
                "must be longer than heartbeat_period_s")
        in_range(self, "tpdo_timeout_periods", 0.0, 1.0, open_lo=True)
        in_range(self, "tpdo_miss_cycles", 1, 1000)
        in_range(self, "tpdo_miss_weight", 0, 1000)
        in_range(self, "tpdo_leak_limit", 1, 100000)
        positive(self, "feedback_max_age_s")
        positive(self, "ramp_in_s")
        positive(self, "state_timeout_s")
        non_negative(self, "rpdo_timeout_periods")
        positive(self, "quick_stop_deceleration_m_s2")
        if self.drive_lag_s is not None:
            in_range(self, "drive_lag_s", 0.0, 1.0)
        if self.drive:
            self._check_drive_table()

    def _check_drive_table(self) -> None:
        ids = [d.node_id for d in self.drive]
        if len(self.drive) != 6:
            raise ConfigError(f"[[can.drive]]: {len(self.drive)} tables; needs six, one per leg, "
                              "leg 1 first")
        dup = sorted({n for n in ids if ids.count(n) > 1})
        if dup:
            raise ConfigError(f"[[can.drive]]: node_id {dup[0]} appears twice; each leg has its own drive")
        for leg, (entry, n) in enumerate(zip(self.drive, self.node_ids, strict=True), 1):
            if entry.node_id != n:
                raise ConfigError(f"[[can.drive]] number {leg}: node_id {entry.node_id}, but can.node_ids "
                                  f"gives leg {leg} node {n}; list the drives in leg order, with "
                                  "node_ids the same ids")

    def units_of(self, leg: int) -> LegUnits:
        """A leg's (0-based) position units: its [[can.drive]] table, or this project's drives'."""
        if not self.drive:
            return OWN_UNITS
        d = self.drive[leg]
        return LegUnits(d.counts_per_m, d.polarity, d.offset_counts)
