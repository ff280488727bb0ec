"""Write the seed corpus for fuzz_frame.c (run once; the output is committed).

Each seed is a script in the fuzz target's encoding: op 0 = frame
(selector into its id table, dlc, 8 data bytes), op 1 = process (u16 x 100 us),
op 2 = set the position sensor (u24, offset by -20000 counts).
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

IDS = {0x000: 0, 0x080: 1, 0x081: 2, 0x181: 3, 0x201: 4, 0x301: 5, 0x581: 6, 0x601: 7, 0x701: 8, 0x77F: 9}


def frame(cob: int, data: bytes) -> bytes:
    return bytes([0, IDS[cob], len(data)]) + data.ljust(8, b"\0")


def wait(us: int) -> bytes:
    return bytes([1]) + struct.pack("<H", us // 100)


def pos(counts: int) -> bytes:
    return bytes([2]) + struct.pack("<I", counts + 20000)[:3]


def rpdo(cw: int, target: int) -> bytes:
    return frame(0x201, struct.pack("<Hi", cw, target))


def sdo_write(index: int, sub: int, value: int, size: int) -> bytes:
    cmd = 0x23 | ((4 - size) << 2)
    return frame(0x601, struct.pack("<BHBI", cmd, index, sub, value))


SYNC = frame(0x080, b"")
START = frame(0x000, b"\x01\x01")
ENABLE = START + b"".join(rpdo(cw, 0) + SYNC for cw in (0x06, 0x07, 0x0F))

SEEDS: dict[str, bytes] = {
    "enable": ENABLE + wait(10000),
    "stream": ENABLE
    + b"".join(rpdo(0x0F, 500 * k) + SYNC + wait(10000) + pos(500 * k) for k in range(20)),
    "jump": ENABLE + rpdo(0x0F, 50000) + SYNC + wait(1000) + rpdo(0x80, 0) + SYNC,
    "heartbeat": sdo_write(0x1016, 1, (0x7F << 16) | 50, 4) + frame(0x77F, b"\x05") + wait(60000),
    "remap": sdo_write(0x1800, 1, 0x80000181, 4)
    + sdo_write(0x1A00, 0, 0, 1)
    + sdo_write(0x1A00, 1, 0x60410010, 4)
    + sdo_write(0x1A00, 2, 0x60620020, 4)
    + sdo_write(0x1A00, 0, 2, 1)
    + sdo_write(0x1800, 1, 0x181, 4)
    + START
    + SYNC,
    "quickstop": ENABLE + rpdo(0x02, 0) + SYNC + wait(20000) + rpdo(0x0F, 0) + SYNC,
    "upload": frame(0x601, bytes([0x40, 0x18, 0x10, 0x04, 0, 0, 0, 0]))
    + frame(0x601, bytes([0xE0] + [0] * 7)),
}


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "corpus")
    out.mkdir(parents=True, exist_ok=True)
    for name, blob in SEEDS.items():
        (out / f"seed-{name}").write_bytes(blob)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
