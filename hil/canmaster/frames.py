"""The frames the master sends and parses, as values: built apart from sending them.

Pure: no python-can here, so the bytes are tested exactly (and against the
drive's shared vectors, ``firmware_proto/vectors/frames.txt``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from hil.canmaster import objects as od

_RPDO = struct.Struct("<Hi")
_EMCY = struct.Struct("<HB5s")


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame with an 11-bit identifier."""

    cob_id: int
    data: bytes = b""

    def __post_init__(self) -> None:
        if not 0 <= self.cob_id <= 0x7FF:
            raise ValueError(f"COB-ID 0x{self.cob_id:X} is not an 11-bit identifier")
        if len(self.data) > 8:
            raise ValueError(f"{len(self.data)} data bytes in a classic CAN frame")

    def __str__(self) -> str:
        return " ".join([f"{self.cob_id:03X}", *(f"{b:02X}" for b in self.data)])


def _node(node: int) -> int:
    if not 1 <= node <= 127:
        raise ValueError(f"node id must be 1..127, not {node}")
    return node


def nmt(command: int, node: int) -> CanFrame:
    """NMT command to one node, or to all with node 0."""
    if node != 0:
        _node(node)
    return CanFrame(od.COB_NMT, bytes([command & 0xFF, node]))


def sync() -> CanFrame:
    """SYNC without a counter (0x1019 = 0): zero data bytes."""
    return CanFrame(od.COB_SYNC)


def heartbeat(node: int, state: int) -> CanFrame:
    return CanFrame(od.COB_HEARTBEAT + _node(node), bytes([state & 0x7F]))


def rpdo1(node: int, controlword: int, target_counts: int) -> CanFrame:
    """RPDO1 as the master maps it: controlword u16, target position i32."""
    if not -(2**31) <= target_counts < 2**31:
        raise ValueError(f"target {target_counts} does not fit an INTEGER32")
    return CanFrame(od.COB_RPDO1 + _node(node), _RPDO.pack(controlword & 0xFFFF, target_counts))


@dataclass(frozen=True)
class Tpdo1:
    statusword: int
    position_counts: int


def parse_tpdo1(data: bytes) -> Tpdo1:
    """TPDO1 as the master maps it: statusword u16, position actual i32."""
    if len(data) != od.PDO_BYTES:
        raise ValueError(f"TPDO1 carries {od.PDO_BYTES} bytes, got {len(data)}")
    sw, pos = _RPDO.unpack(bytes(data))
    return Tpdo1(int(sw), int(pos))


@dataclass(frozen=True)
class Emcy:
    code: int
    error_register: int
    manufacturer: bytes


def parse_emcy(data: bytes) -> Emcy:
    if len(data) != 8:
        raise ValueError(f"EMCY carries 8 bytes, got {len(data)}")
    code, reg, mfr = _EMCY.unpack(bytes(data))
    return Emcy(int(code), int(reg), bytes(mfr))


def parse_heartbeat(data: bytes) -> int:
    """The NMT state of a heartbeat (bit 7 is node guarding's toggle, not a state)."""
    if len(data) != 1:
        raise ValueError(f"a heartbeat carries 1 byte, got {len(data)}")
    return data[0] & 0x7F

