"""Worst-case bus load of the cycle (pure).

Classic CAN, 11-bit identifier, n data bytes: 34 + 8n bits are subject to bit
stuffing (SOF, identifier, control, data, CRC), 13 are not (CRC delimiter, ACK,
EOF, intermission), and stuffing adds at most one bit per four after the
first, so a frame takes at most

    34 + 8n + 13 + floor((34 + 8n - 1) / 4)   bit times

(0 bytes: 55, 1 byte: 65, 6 bytes: 115, 8 bytes: 135). The bound is the one of
Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability
analysis: refuted, revisited and revised", Real-Time Systems 35 (2007).

Per cycle: one SYNC (0 bytes), one RPDO1 and one TPDO1 (6 bytes each) per
drive; per heartbeat period one heartbeat (1 byte) from each drive and one
from the master.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.canmaster.objects import PDO_BYTES


def frame_bits(n_bytes: int) -> int:
    """Worst-case length of one classic CAN frame with an 11-bit id, bit times."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame has 0..8 data bytes, not {n_bytes}")
    stuffed = 34 + 8 * n_bytes
    return stuffed + 13 + (stuffed - 1) // 4


def cycle_bits(n_drives: int = 6, pdo_bytes: int = PDO_BYTES) -> int:
    """SYNC + n RPDOs + n TPDOs, bit times (1435 for six drives with 6-byte PDOs)."""
    return frame_bits(0) + 2 * n_drives * frame_bits(pdo_bytes)


@dataclass(frozen=True)
class BusBudget:
    rate_hz: float
    bitrate: int
    n_drives: int
    heartbeat_period_s: float
    cycle_bits: int
    heartbeat_bits_per_s: float
    bits_per_s: float
    load: float  # worst case, 0..1
    limit: float
    max_rate_hz: float  # highest rate within ``limit``

    @property
    def ok(self) -> bool:
        return self.load <= self.limit

    def line(self) -> str:
        return (f"{self.rate_hz:g} Hz needs {100 * self.load:.1f} % of {self.bitrate / 1000:g} kbit/s "
                f"worst case ({self.cycle_bits} bit/cycle: SYNC + {self.n_drives} RPDO + "
                f"{self.n_drives} TPDO, + {self.heartbeat_bits_per_s:.0f} bit/s heartbeats); "
                f"the limit is {100 * self.limit:.0f} %, i.e. at most {self.max_rate_hz:.0f} Hz")

    def as_dict(self) -> dict[str, float | int]:
        return {
            "rate_hz": self.rate_hz, "bitrate": self.bitrate, "n_drives": self.n_drives,
            "cycle_bits": self.cycle_bits, "heartbeat_bits_per_s": self.heartbeat_bits_per_s,
            "worst_case_bits_per_s": self.bits_per_s, "worst_case_load": self.load,
            "load_limit": self.limit, "max_rate_hz": self.max_rate_hz,
        }


def budget(rate_hz: float, bitrate: int, *, n_drives: int = 6, heartbeat_period_s: float = 0.1,
           limit: float = 0.70, pdo_bytes: int = PDO_BYTES) -> BusBudget:
    if rate_hz <= 0 or bitrate <= 0 or heartbeat_period_s <= 0:
        raise ValueError("rate, bitrate and heartbeat period must be > 0")
    cyc = cycle_bits(n_drives, pdo_bytes)
    hb = (n_drives + 1) * frame_bits(1) / heartbeat_period_s
    total = rate_hz * cyc + hb
    max_rate = max(0.0, (limit * bitrate - hb) / cyc)
    return BusBudget(rate_hz, bitrate, n_drives, heartbeat_period_s, cyc, hb, total,
                     total / bitrate, limit, max_rate)
