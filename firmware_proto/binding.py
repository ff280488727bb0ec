"""ctypes binding to one instance of the C drive core (host HAL)."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from enum import IntEnum

from firmware_proto import _lib
from firmware_proto.frames import Frame

COUNTS_PER_M = 1_000_000  # position unit: 1 count = 1 um of stroke


class Nmt(IntEnum):
    INITIALISING = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class State402(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


class SdoAbort(Exception):
    """A local object access refused with a CiA 301 abort code."""

    def __init__(self, index: int, sub: int, code: int) -> None:
        super().__init__(f"0x{index:04X}:{sub:02X} aborted 0x{code:08X}")
        self.index, self.sub, self.code = index, sub, code


@dataclass(frozen=True)
class OdEntry:
    """One row of the C object-dictionary table."""

    index: int
    sub: int
    access: str  # "ro", "wo", "rw", "const"
    data_type: int  # CiA 301 type code, e.g. 0x0007 = UNSIGNED32
    pdo_rx: bool
    pdo_tx: bool
    node_relative: bool  # default is $NODEID + default
    record: bool
    low: int
    high: int
    default: int
    name: str


_ACCESS = {0: "ro", 1: "wo", 2: "rw", 3: "const"}


def od_table(lib: ctypes.CDLL | None = None) -> list[OdEntry]:
    lib = lib or _lib.load()
    out: list[OdEntry] = []
    idx, typ = ctypes.c_uint16(), ctypes.c_uint16()
    sub, acc, flags = ctypes.c_uint8(), ctypes.c_uint8(), ctypes.c_uint8()
    lo, hi, df = ctypes.c_int64(), ctypes.c_int64(), ctypes.c_int64()
    name = ctypes.c_char_p()
    i = 0
    r = ctypes.byref
    while lib.host_od_entry(i, r(idx), r(sub), r(acc), r(typ), r(flags), r(lo), r(hi), r(df), r(name)):
        f = flags.value
        out.append(
            OdEntry(
                idx.value, sub.value, _ACCESS[acc.value], typ.value, bool(f & 1), bool(f & 2),
                bool(f & 4), bool(f & 8), lo.value, hi.value, df.value,
                (name.value or b"").decode(),
            )
        )
        i += 1
    return out


class DriveCore:
    """The C core of one drive: frames in, frames out, time passed in."""

    def __init__(self, node_id: int, serial: int = 0) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id must be 1..127, not {node_id}")
        self._lib = _lib.load()
        words = (self._lib.host_drive_size() + 7) // 8
        self._mem = (ctypes.c_uint64 * words)()  # 8-byte aligned, owned by Python
        self._h = ctypes.cast(self._mem, ctypes.c_void_p)
        self.node_id = node_id
        self._lib.host_drive_init(self._h, node_id, serial & 0xFFFFFFFF)
        self._id = ctypes.c_uint16()
        self._dlc = ctypes.c_uint8()
        self._buf = (ctypes.c_uint8 * 8)()

    def rx(self, frame: Frame) -> None:
        n = len(frame.data)
        buf = (ctypes.c_uint8 * 8).from_buffer_copy(frame.data[:8].ljust(8, b"\0"))
        # A DLC above 8 is passed through so the core can count it.
        self._lib.host_drive_rx(self._h, frame.cob_id & 0x1FFFFFFF, frame.flags & 3, buf, min(n, 15))

    def process(self, elapsed_us: int) -> None:
        self._lib.host_drive_process(self._h, max(0, min(int(elapsed_us), 0xFFFFFFFF)))

    def set_position_counts(self, counts: int) -> None:
        self._lib.host_drive_set_position(self._h, max(-(2**31), min(int(counts), 2**31 - 1)))

    def pop_tx(self) -> list[Frame]:
        out: list[Frame] = []
        r = ctypes.byref
        while self._lib.host_drive_pop_tx(self._h, r(self._id), self._buf, r(self._dlc)):
            out.append(Frame(self._id.value, bytes(self._buf[: self._dlc.value])))
        return out

    @property
    def pulse_ns(self) -> int:
        return int(self._lib.host_drive_pulse_ns(self._h))

    @property
    def fault_output(self) -> bool:
        return bool(self._lib.host_drive_fault_output(self._h))

    @property
    def nmt_state(self) -> Nmt:
        return Nmt(self._lib.host_drive_nmt_state(self._h))

    @property
    def state(self) -> State402:
        return State402(self._lib.host_drive_402_state(self._h))

    def read(self, index: int, sub: int = 0) -> int:
        """Local read (no bus); raw unsigned value, abort codes as SdoAbort."""
        v = ctypes.c_uint32()
        code = int(self._lib.host_drive_read(self._h, index, sub, ctypes.byref(v)))
        if code:
            raise SdoAbort(index, sub, code)
        return int(v.value)

    def write(self, index: int, sub: int, value: int, size: int) -> None:
        code = int(self._lib.host_drive_write(self._h, index, sub, value & 0xFFFFFFFF, size))
        if code:
            raise SdoAbort(index, sub, code)

    @property
    def statusword(self) -> int:
        return self.read(0x6041)

    @property
    def position_counts(self) -> int:
        return ctypes.c_int32(self.read(0x6064)).value

    @property
    def demand_counts(self) -> int:
        """0x6062: the interpolated position demand the servo output is made from."""
        return ctypes.c_int32(self.read(0x6062)).value
