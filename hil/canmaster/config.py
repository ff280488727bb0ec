"""[can] section: the bus and the drives it talks to."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import in_range, positive, require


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
    tpdo_timeout_periods: float = 0.8
    ramp_in_s: float = 0.1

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
        positive(self, "ramp_in_s")
