"""CANopen frames as values: builders that do not send, so tests check bytes.

COB-IDs follow the CiA 301 predefined connection set; see ``README.md``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL = 0x01, 0x02, 0x80
NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x81, 0x82

FLAG_EXT, FLAG_RTR = 0x01, 0x02


@dataclass(frozen=True)
class Frame:
    """One classic CAN frame: 11-bit COB-ID (29-bit with FLAG_EXT), 0..8 bytes."""

    cob_id: int
    data: bytes = b""
    flags: int = 0

    def __str__(self) -> str:
        return f"{self.cob_id:03X} " + " ".join(f"{b:02X}" for b in self.data)


def nmt(command: int, node: int) -> Frame:
    return Frame(0x000, bytes([command, node]))


def sync() -> Frame:
    return Frame(0x080)


def heartbeat(node: int, state: int) -> Frame:
    return Frame(0x700 + node, bytes([state]))


def sdo_upload(node: int, index: int, sub: int) -> Frame:
    return Frame(0x600 + node, struct.pack("<BHB4x", 0x40, index, sub))


def sdo_download(node: int, index: int, sub: int, value: int, size: int) -> Frame:
    """Expedited download of ``size`` bytes (1, 2 or 4), size indicated."""
    if size not in (1, 2, 4):
        raise ValueError(f"expedited size must be 1, 2 or 4, not {size}")
    raw = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little").ljust(4, b"\0")
    return Frame(0x600 + node, struct.pack("<BHB", 0x23 | ((4 - size) << 2), index, sub) + raw)


def sdo_abort_code(frame: Frame) -> int | None:
    """The abort code of an SDO abort response, None for any other frame."""
    if len(frame.data) == 8 and frame.data[0] == 0x80:
        code: int = struct.unpack_from("<I", frame.data, 4)[0]
        return code
    return None


def rpdo1(node: int, controlword: int, target_counts: int) -> Frame:
    """RPDO1 with the default mapping {0x6040 u16, 0x607A i32}."""
    return Frame(0x200 + node, struct.pack("<Hi", controlword, target_counts))


def parse_tpdo1(data: bytes) -> tuple[int, int]:
    """(statusword, position actual) from TPDO1 with the default mapping."""
    sw, pos = struct.unpack("<Hi", data[:6])
    return int(sw), int(pos)


def parse_emcy(data: bytes) -> tuple[int, int, bytes]:
    """(error code, error register, manufacturer bytes) of an EMCY frame."""
    code, reg = struct.unpack_from("<HB", data)
    return int(code), int(reg), bytes(data[3:8])
