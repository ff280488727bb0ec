"""Self-tests of the foreign drive double (tests/can/foreign_drive.py).

A canopen Network with RemoteNodes on an empty object dictionary does by hand what a master
does (raw SDO bytes, NMT, SYNC, RPDOs) on python-can's virtual interface, one channel per test.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import canopen
import pytest
from canopen.objectdictionary import ObjectDictionary, datatypes

from tests.can.foreign_drive import (
    EDS_PATH,
    ForeignDrive,
    ForeignDrives,
    ForeignParams,
    State402,
    lookup,
)

ROOT = Path(__file__).resolve().parents[2]
NODE = 21
MASTER_ID = 1
WAIT_S = 10.0  # generous: a busy 2-core host
FAST_ENABLE_S = 0.2  # the enable delay of tests that are not about it


class _Recorder(can.Listener):
    def __init__(self, master: Master):
        self.master = master

    def on_message_received(self, msg: can.Message) -> None:
        with self.master.cond:
            self.master.frames.append(msg)
            self.master.cond.notify_all()


class Master:
    """The master side: every frame it receives is kept for the tests to wait on."""

    def __init__(self, channel: str):
        self.frames: list[can.Message] = []
        self.cond = threading.Condition()
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # canopen's 1 s would hold every disconnect for up to 1 s
        self.network.listeners.append(_Recorder(self))
        self.network.connect(interface="virtual", channel=channel)
        self.nodes: dict[int, canopen.RemoteNode] = {}

    def close(self) -> None:
        self.network.disconnect()

    def node(self, node_id: int) -> canopen.RemoteNode:
        if node_id not in self.nodes:
            node = canopen.RemoteNode(node_id, ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = 3.0
            self.network.add_node(node)
            self.nodes[node_id] = node
        return self.nodes[node_id]

    # SDO, raw bytes
    def read(self, node_id: int, index: int, sub: int = 0) -> bytes:
        return bytes(self.node(node_id).sdo.upload(index, sub))

    def write(self, node_id: int, index: int, sub: int, data: bytes) -> None:
        self.node(node_id).sdo.download(index, sub, data)

    def read_int(self, node_id: int, index: int, sub: int = 0, signed: bool = False) -> int:
        return int.from_bytes(self.read(node_id, index, sub), "little", signed=signed)

    def abort_code(self, action: Callable[[], object]) -> int:
        with pytest.raises(canopen.SdoAbortedError) as info:
            action()
        return int(info.value.code)

    # NMT, SYNC, PDOs
    def nmt(self, command: int, node_id: int) -> None:
        self.network.send_message(0x000, bytes([command, node_id]))

    def sync(self) -> None:
        self.network.send_message(0x080, b"")

    def send(self, can_id: int, data: bytes) -> None:
        self.network.send_message(can_id, data)

    def mark(self) -> int:
        with self.cond:
            return len(self.frames)

    def since(self, mark: int, can_id: int | None = None) -> list[can.Message]:
        with self.cond:
            return [m for m in self.frames[mark:] if can_id is None or m.arbitration_id == can_id]

    def wait_frame(self, can_id: int, mark: int = 0, timeout: float = WAIT_S,
                   match: Callable[[can.Message], bool] = lambda m: True) -> can.Message:
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                for m in self.frames[mark:]:
                    if m.arbitration_id == can_id and match(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no frame 0x{can_id:03X} within {timeout} s")
                self.cond.wait(left)

    def statusword(self, node_id: int) -> int:
        return self.read_int(node_id, 0x6041)


def wait_until(condition: Callable[[], bool], timeout: float = WAIT_S, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(0.005)


def u8(v: int) -> bytes:
    return struct.pack("<B", v)


def u16(v: int) -> bytes:
    return struct.pack("<H", v)


def u32(v: int) -> bytes:
    return struct.pack("<I", v)


def i8(v: int) -> bytes:
    return struct.pack("<b", v)


def i16(v: int) -> bytes:
    return struct.pack("<h", v)


def i32(v: int) -> bytes:
    return struct.pack("<i", v)


def counts(stroke_m: float, offset: int = 150000) -> int:
    """The foreign drive's counts of a stroke (absolute encoder): polarity -1, 819200 counts/m."""
    return round(-819200 * stroke_m + offset)


Rig = Callable[..., tuple[ForeignDrives, Master]]


@pytest.fixture
def rig(channel: str) -> Iterator[Rig]:
    made: list[tuple[ForeignDrives, Master]] = []

    def make(*params: ForeignParams) -> tuple[ForeignDrives, Master]:
        master = Master(channel)  # first, so that it sees the drives' boot-ups
        drives = ForeignDrives(params or (ForeignParams(NODE),), channel=channel)
        made.append((drives, master))
        drives.start()
        return drives, master

    yield make
    for drives, master in made:
        drives.stop()
        master.close()
        for d in drives.drives:
            assert d.internal_errors == []


# ---------------------------------------------------------------------- CiA 301 configuration
def map_pdo(m: Master, node_id: int, comm: int, entries: list[int], ttype: int) -> None:
    """Reconfigure a PDO the CiA 301 way: invalidate, type, mapping count 0, entries, count, valid."""
    cob = m.read_int(node_id, comm, 1)
    m.write(node_id, comm, 1, u32(cob | 0x80000000))
    m.write(node_id, comm, 2, u8(ttype))
    mapping = comm + 0x200
    m.write(node_id, mapping, 0, u8(0))
    for k, entry in enumerate(entries, start=1):
        m.write(node_id, mapping, k, u32(entry))
    m.write(node_id, mapping, 0, u8(len(entries)))
    m.write(node_id, comm, 1, u32(cob & 0x7FF))


def set_comm(m: Master, node_id: int, comm: int, sub: int, data: bytes) -> None:
    """Write a PDO communication parameter that may only change while the PDO is invalid."""
    cob = m.read_int(node_id, comm, 1)
    m.write(node_id, comm, 1, u32(cob | 0x80000000))
    m.write(node_id, comm, sub, data)
    m.write(node_id, comm, 1, u32(cob & 0x7FF))


def set_mode(m: Master, node_id: int, mode: int) -> None:
    m.write(node_id, 0x6060, 0, i8(mode))
    # the display lags the request: read it back until it follows
    wait_until(lambda: m.read_int(node_id, 0x6061, signed=True) == mode, what="mode display")


def wait_state(m: Master, node_id: int, state: int, timeout: float = WAIT_S) -> None:
    """Until statusword & 0x6F shows ``state`` (by SDO, as a master polls)."""
    wait_until(lambda: m.statusword(node_id) & 0x6F == state, timeout,
               what=f"node {node_id}: statusword & 0x6F == 0x{state:02X}")


def enable(m: Master, node_id: int, timeout: float = WAIT_S) -> None:
    """The 402 walk by SDO, timed in seconds (the drive takes its time)."""
    for controlword, state in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
        m.write(node_id, 0x6040, 0, u16(controlword))
        wait_state(m, node_id, state, timeout)


def csp_setup(m: Master, node_id: int) -> None:
    """RPDO1 controlword + target, TPDO1 statusword + position, both at every SYNC; CSP, OPERATIONAL."""
    map_pdo(m, node_id, 0x1400, [0x60400010, 0x607A0020], ttype=1)
    map_pdo(m, node_id, 0x1800, [0x60410010, 0x60640020], ttype=1)
    m.write(node_id, 0x1801, 1, u32(0x80000280 + node_id))  # no asynchronous TPDO2
    set_mode(m, node_id, 8)
    m.nmt(0x01, node_id)


def cycle(m: Master, node_id: int, target: int, controlword: int = 0x0F, period_s: float = 0.005) -> None:
    m.send(0x200 + node_id, u16(controlword) + i32(target))
    m.sync()
    time.sleep(period_s)  # pacing of the cycle, not synchronisation


# ---------------------------------------------------------------------- the EDS
@pytest.mark.parametrize(("index", "sub", "data_type", "access"), [
    (0x1000, 0, datatypes.UNSIGNED32, "ro"), (0x1001, 0, datatypes.UNSIGNED8, "ro"),
    (0x1006, 0, datatypes.UNSIGNED32, "rw"), (0x1007, 0, datatypes.UNSIGNED32, "rw"),
    (0x1016, 1, datatypes.UNSIGNED32, "rw"), (0x1017, 0, datatypes.UNSIGNED16, "rw"),
    (0x1018, 4, datatypes.UNSIGNED32, "ro"), (0x1029, 1, datatypes.UNSIGNED8, "rw"),
    (0x1403, 5, datatypes.UNSIGNED16, "rw"), (0x1603, 8, datatypes.UNSIGNED32, "rw"),
    (0x1803, 3, datatypes.UNSIGNED16, "rw"), (0x1A03, 0, datatypes.UNSIGNED8, "rw"),
    (0x2000, 0, datatypes.UNSIGNED8, "rw"), (0x2001, 0, datatypes.UNSIGNED8, "rw"),
    (0x603F, 0, datatypes.UNSIGNED16, "ro"), (0x6007, 0, datatypes.INTEGER16, "rw"),
    (0x6040, 0, datatypes.UNSIGNED16, "rw"), (0x6041, 0, datatypes.UNSIGNED16, "ro"),
    (0x605A, 0, datatypes.INTEGER16, "rw"), (0x6060, 0, datatypes.INTEGER8, "rw"),
    (0x6061, 0, datatypes.INTEGER8, "ro"), (0x6062, 0, datatypes.INTEGER32, "ro"),
    (0x6064, 0, datatypes.INTEGER32, "ro"), (0x6065, 0, datatypes.UNSIGNED32, "rw"),
    (0x606C, 0, datatypes.INTEGER32, "ro"), (0x607A, 0, datatypes.INTEGER32, "rw"),
    (0x607C, 0, datatypes.INTEGER32, "rw"), (0x607D, 2, datatypes.INTEGER32, "rw"),
    (0x6085, 0, datatypes.UNSIGNED32, "rw"), (0x6098, 0, datatypes.INTEGER8, "rw"),
    (0x6099, 2, datatypes.UNSIGNED32, "rw"), (0x609A, 0, datatypes.UNSIGNED32, "rw"),
    (0x60C2, 1, datatypes.UNSIGNED8, "rw"), (0x60C2, 2, datatypes.INTEGER8, "rw"),
    (0x60F4, 0, datatypes.INTEGER32, "ro"), (0x60FF, 0, datatypes.INTEGER32, "rw"),
    (0x6502, 0, datatypes.UNSIGNED32, "ro"),
])
def test_eds_objects(index: int, sub: int, data_type: int, access: str) -> None:
    var = lookup(canopen.import_od(str(EDS_PATH), NODE), index, sub)
    assert var is not None
    assert (var.data_type, var.access_type) == (data_type, access)


def test_eds_has_no_following_error_timeout() -> None:
    od = canopen.import_od(str(EDS_PATH), NODE)
    assert 0x6066 not in od and 0x1019 not in od


# ---------------------------------------------------------------------- NMT
def test_boot_up_at_power_up_and_after_resets(rig: Rig) -> None:
    drives, m = rig()
    m.wait_frame(0x700 + NODE, match=lambda f: bytes(f.data) == b"\x00")
    for command in (0x81, 0x82):  # reset node, reset communication
        mark = m.mark()
        m.nmt(command, NODE)
        m.wait_frame(0x700 + NODE, mark, match=lambda f: bytes(f.data) == b"\x00")
        wait_until(lambda: drives.drive(NODE).nmt_state == 0x7F, what="PRE-OPERATIONAL")
    m.write(NODE, 0x1017, 0, u16(20))  # heartbeat producer, set by the master
    for command, state in ((0x01, b"\x05"), (0x02, b"\x04")):
        mark = m.mark()
        m.nmt(command, NODE)
        m.wait_frame(0x700 + NODE, mark, match=lambda f, s=state: bytes(f.data) == s)
    m.node(NODE).sdo.RESPONSE_TIMEOUT = 0.3
    with pytest.raises(canopen.SdoCommunicationError):
        m.read(NODE, 0x1000)  # STOPPED: no SDO
    mark = m.mark()
    m.nmt(0x80, NODE)
    m.wait_frame(0x700 + NODE, mark, match=lambda f: bytes(f.data) == b"\x7f")
    assert m.read_int(NODE, 0x1000) == 0x00020192


# ---------------------------------------------------------------------- SDO
def test_identity_and_device_type(rig: Rig) -> None:
    _, m = rig(ForeignParams(NODE), ForeignParams(22))
    for node in (NODE, 22):
        assert m.read_int(node, 0x1000) == 0x00020192
        assert [m.read_int(node, 0x1018, k) for k in range(1, 5)] == [
            0x00ACE402, 0x00001402, 0x00020003, 0x1000 + node]
        assert m.read_int(node, 0x6502) == 0xA0  # CSP | homing
    assert m.read(NODE, 0x1008) == b"FD-402 foreign servo"  # a segmented upload


def test_abort_codes(rig: Rig) -> None:
    drives, m = rig()
    assert m.abort_code(lambda: m.read(NODE, 0x6066)) == 0x06020000
    assert m.abort_code(lambda: m.write(NODE, 0x6066, 0, u16(100))) == 0x06020000
    assert m.abort_code(lambda: m.read(NODE, 0x1018, 5)) == 0x06090011
    assert m.abort_code(lambda: m.read(NODE, 0x1016, 7)) == 0x06090011  # an ARRAY, strictly
    assert m.abort_code(lambda: m.write(NODE, 0x6041, 0, u16(0))) == 0x06010002
    assert m.abort_code(lambda: m.write(NODE, 0x6060, 0, i8(1))) == 0x06090030
    assert m.abort_code(lambda: m.write(NODE, 0x6007, 0, i16(4))) == 0x06090030
    set_mode(m, NODE, 8)
    assert (0x6066, 0, 0x06020000) in drives.drive(NODE).sdo_aborts


def test_interpolation_period_only_index_minus_3(rig: Rig) -> None:
    _, m = rig()
    m.write(NODE, 0x60C2, 1, u8(200))
    assert m.abort_code(lambda: m.write(NODE, 0x60C2, 2, i8(-4))) == 0x06090030  # 200 x 10^-4 s
    m.write(NODE, 0x60C2, 1, u8(20))
    m.write(NODE, 0x60C2, 2, i8(-3))  # 20 x 10^-3 s
    assert (m.read_int(NODE, 0x60C2, 1), m.read_int(NODE, 0x60C2, 2, signed=True)) == (20, -3)


def test_pdo_parameters_only_change_while_invalid(rig: Rig) -> None:
    _, m = rig()
    cob = m.read_int(NODE, 0x1800, 1)
    assert cob == 0x180 + NODE
    assert m.abort_code(lambda: m.write(NODE, 0x1800, 3, u16(10))) == 0x08000022
    assert m.abort_code(lambda: m.write(NODE, 0x1800, 1, u32(0x190 + NODE))) == 0x08000022
    assert m.abort_code(lambda: m.write(NODE, 0x1A00, 1, u32(0x60640020))) == 0x08000022
    m.write(NODE, 0x1800, 1, u32(cob))  # the same id while valid is fine
    m.write(NODE, 0x1800, 1, u32(cob | 0x80000000))
    m.write(NODE, 0x1800, 3, u16(10))
    assert m.abort_code(lambda: m.write(NODE, 0x1A00, 1, u32(0x60640020))) == 0x08000022  # sub0 != 0
    m.write(NODE, 0x1A00, 0, u8(0))
    m.write(NODE, 0x1A00, 1, u32(0x60660010))  # entries are checked when sub0 is set
    assert m.abort_code(lambda: m.write(NODE, 0x1A00, 0, u8(1))) == 0x06040041
    m.write(NODE, 0x1A00, 1, u32(0x60640010))  # wrong length
    assert m.abort_code(lambda: m.write(NODE, 0x1A00, 0, u8(1))) == 0x06040041
    for k in range(1, 4):
        m.write(NODE, 0x1A00, k, u32(0x60640020))
    assert m.abort_code(lambda: m.write(NODE, 0x1A00, 0, u8(3))) == 0x06040042
    m.write(NODE, 0x1A00, 0, u8(2))
    m.write(NODE, 0x1800, 1, u32(0x190 + NODE))  # a new id from invalid: fine
    assert m.read_int(NODE, 0x1800, 1) == 0x190 + NODE
    assert m.read_int(NODE, 0x1800, 3) == 10


def test_tpdo1_mapped_and_sent_at_sync(rig: Rig) -> None:
    stroke = 0.0375
    drives, m = rig(ForeignParams(NODE, encoder="absolute", start_stroke_m=stroke))
    map_pdo(m, NODE, 0x1800, [0x60410010, 0x60640020], ttype=1)
    m.nmt(0x01, NODE)
    wait_until(lambda: drives.drive(NODE).nmt_state == 0x05, what="OPERATIONAL")
    mark = m.mark()
    m.sync()
    frame = m.wait_frame(0x180 + NODE, mark)
    assert len(frame.data) == 6
    statusword, position = struct.unpack("<Hi", bytes(frame.data))
    assert statusword & 0x4F == 0x40  # SWITCH ON DISABLED
    assert position == counts(stroke)  # polarity -1, offset 150000


def test_async_tpdo2_until_invalidated(rig: Rig) -> None:
    _, m = rig(ForeignParams(NODE, encoder="absolute"))
    cob = 0x280 + NODE
    time.sleep(0.3)  # PRE-OPERATIONAL: a window in which no PDO may appear
    assert m.since(0, cob) == []
    mark = m.mark()
    m.nmt(0x01, NODE)
    first = m.wait_frame(cob, mark)
    m.wait_frame(cob, mark, match=lambda f: f is not first)
    assert struct.unpack("<i", bytes(first.data)) == (counts(0.002),)
    m.write(NODE, 0x1801, 1, u32(0x80000000 | cob))
    mark = m.mark()
    time.sleep(0.35)  # over three event timer periods: none may come
    assert m.since(mark, cob) == []


# ---------------------------------------------------------------------- CiA 402
def test_enable_takes_seconds_not_cycles(rig: Rig) -> None:
    drives, m = rig()
    assert m.statusword(NODE) & 0x4F == 0x40
    for controlword, state in ((0x06, 0x21), (0x07, 0x23)):
        m.write(NODE, 0x6040, 0, u16(controlword))
        wait_state(m, NODE, state)
    m.write(NODE, 0x6040, 0, u16(0x0F))
    started = time.monotonic()
    time.sleep(0.3)  # 60 cycles at 200 Hz: a master counting cycles would give up here
    statusword = m.statusword(NODE)
    if time.monotonic() - started < 1.0:  # a host stalled for over a second proves nothing
        assert statusword & 0x6F == 0x23
    wait_state(m, NODE, 0x27, timeout=3.0 + WAIT_S)
    assert drives.drive(NODE).state is State402.OPERATION_ENABLED


def test_csp_moves_the_leg_with_the_drives_polarity(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    drive = drives.drive(NODE)
    csp_setup(m, NODE)
    enable(m, NODE)
    here = m.read_int(NODE, 0x6064, signed=True)
    assert here == counts(0.002)
    goal_m, step_m = 0.040, 0.05 * 0.005  # 50 mm/s at 200 Hz
    stroke = 0.002
    while stroke < goal_m:
        stroke = min(goal_m, stroke + step_m)
        cycle(m, NODE, counts(stroke))
    for _ in range(40):
        cycle(m, NODE, counts(goal_m))
    wait_until(lambda: abs(drive.stroke_m - goal_m) < 2e-4, what="leg at 40 mm")
    mark = m.mark()
    m.sync()
    statusword, position = struct.unpack("<Hi", bytes(m.wait_frame(0x180 + NODE, mark).data))
    assert statusword & 0x6F == 0x27 and statusword & 0x1000  # following the command value
    assert abs(position - counts(goal_m)) < 200
    assert drive.counters.following_errors == 0 and drive.max_abs_stroke_m <= goal_m + 1e-4


def test_csp_jump_is_a_following_error(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    csp_setup(m, NODE)
    enable(m, NODE)
    mark = m.mark()
    cycle(m, NODE, counts(0.030))
    emcy = m.wait_frame(0x80 + NODE, mark)
    assert bytes(emcy.data[:3]) == b"\x11\x86\x21"
    wait_until(lambda: drives.drive(NODE).state is State402.FAULT, what="FAULT")
    assert m.read_int(NODE, 0x603F) == 0x8611
    assert abs(drives.drive(NODE).stroke_m - 0.002) < 1e-6  # it never moved
    m.write(NODE, 0x6040, 0, u16(0x80))  # fault reset
    wait_until(lambda: m.statusword(NODE) & 0x4F == 0x40, what="SWITCH ON DISABLED")
    assert m.read_int(NODE, 0x603F) == 0 and m.read_int(NODE, 0x1001) == 0


def test_homing_18_on_incremental_retracts_and_references(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="incremental", start_stroke_m=0.050,
                                  powerup_seed=7, enable_delay_s=FAST_ENABLE_S))
    drive = drives.drive(NODE)
    assert not drive.homed
    before = m.read_int(NODE, 0x6064, signed=True)
    assert before != counts(0.050)  # the power-up position is arbitrary
    set_mode(m, NODE, 6)
    m.write(NODE, 0x6098, 0, i8(18))
    m.write(NODE, 0x6099, 1, u32(61440))  # 75 mm/s
    m.write(NODE, 0x607C, 0, i32(150000))
    enable(m, NODE)
    m.write(NODE, 0x6040, 0, u16(0x1F))  # rising edge of bit 4: start
    wait_until(lambda: m.statusword(NODE) & 0x3400 == 0x1400, what="homing attained and target reached")
    assert drive.stroke_m == pytest.approx(0.0, abs=1e-6)
    assert m.read_int(NODE, 0x6064, signed=True) == 150000
    assert drive.homed and drive.min_stroke_m == pytest.approx(0.0, abs=1e-6)
    m.write(NODE, 0x6040, 0, u16(0x0F))
    set_mode(m, NODE, 8)
    for _ in range(20):  # SYNCs without a new target: the stale 0x607A = 0 must not be taken
        m.sync()
        time.sleep(0.005)
    assert drive.stroke_m == pytest.approx(0.0, abs=1e-6)
    assert m.statusword(NODE) & 0x6F == 0x27 and drive.counters.following_errors == 0


def test_tpdo_packs_any_mapped_object(rig: Rig) -> None:
    _, m = rig(ForeignParams(NODE, encoder="absolute"))
    map_pdo(m, NODE, 0x1803, [0x10010008, 0x60610008, 0x606C0020, 0x603F0010], ttype=2)
    m.write(NODE, 0x1803, 1, u32(0x480 + NODE))
    m.nmt(0x01, NODE)
    mark = m.mark()
    for _ in range(4):  # type 2: every second SYNC
        m.sync()
    frame = m.wait_frame(0x480 + NODE, mark)
    assert struct.unpack("<BbiH", bytes(frame.data)) == (0, 0, 0, 0)
    m.wait_frame(0x480 + NODE, mark, match=lambda f: f is not frame)
    time.sleep(0.05)  # the four SYNCs may not give a third
    assert len(m.since(mark, 0x480 + NODE)) == 2


@pytest.mark.parametrize(("option", "final"), [(2, 0x40), (6, 0x07)])
def test_quick_stop_option(rig: Rig, option: int, final: int) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    m.write(NODE, 0x605A, 0, i16(option))
    set_mode(m, NODE, 8)
    enable(m, NODE)
    m.write(NODE, 0x6040, 0, u16(0x02))  # quick stop
    mask = 0x4F if final == 0x40 else 0x6F  # SWITCH ON DISABLED has its own mask
    wait_until(lambda: m.statusword(NODE) & mask == final, what="after quick stop")
    if option >= 5:
        assert drives.drive(NODE).state is State402.QUICK_STOP_ACTIVE
        m.write(NODE, 0x6040, 0, u16(0x0F))  # transition 16
        wait_state(m, NODE, 0x27)
    else:
        assert drives.drive(NODE).state is State402.SWITCH_ON_DISABLED


def test_following_error_when_the_leg_cannot_keep_up(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    drive = drives.drive(NODE)
    csp_setup(m, NODE)
    enable(m, NODE)
    mark = m.mark()
    stroke = 0.002
    for _ in range(200):  # 0.3 m/s: each step is inside the window, the leg is capped at 0.1 m/s
        stroke += 0.3 * 0.005
        cycle(m, NODE, counts(stroke))
        if drive.state is not State402.OPERATION_ENABLED:
            break
    emcy = m.wait_frame(0x80 + NODE, mark)
    assert struct.unpack("<HB", bytes(emcy.data[:3])) == (0x8611, 0x21)
    wait_until(lambda: drive.state is State402.FAULT, what="FAULT")
    assert m.statusword(NODE) & 0x2000  # following error, latched until the fault reset
    assert drive.counters.following_errors == 1


def test_software_limit_clamps_the_demand(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    drive = drives.drive(NODE)
    m.write(NODE, 0x607D, 1, i32(counts(0.010)))  # counts fall as the leg extends: min is the far end
    csp_setup(m, NODE)
    enable(m, NODE)
    stroke = 0.002
    while stroke < 0.020:
        stroke += 0.05 * 0.005
        cycle(m, NODE, counts(stroke))
    for _ in range(20):
        cycle(m, NODE, counts(stroke))
    wait_until(lambda: abs(drive.stroke_m - 0.010) < 1e-4, what="leg at the limit")
    assert m.statusword(NODE) & 0x0800  # internal limit active
    assert drive.demand_max_stroke_m == pytest.approx(0.010, abs=1e-6)
    assert drive.counters.following_errors == 0


# ---------------------------------------------------------------------- communication errors
def test_heartbeat_timeout_quick_stops_into_fault(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", enable_delay_s=FAST_ENABLE_S))
    m.write(NODE, 0x1016, 1, u32(MASTER_ID << 16 | 100))
    m.write(NODE, 0x6007, 0, i16(3))
    csp_setup(m, NODE)
    enable(m, NODE)
    mark = m.mark()
    for _ in range(5):
        m.send(0x700 + MASTER_ID, b"\x05")
        cycle(m, NODE, counts(0.002), period_s=0.02)
    emcy = m.wait_frame(0x80 + NODE, mark)  # once the master falls silent (or a host stall)
    code, register, mfr = struct.unpack("<HB5s", bytes(emcy.data))
    assert (code, register, mfr[0]) == (0x8130, 0x11, MASTER_ID)
    wait_until(lambda: drives.drive(NODE).state is State402.FAULT, what="FAULT")
    assert m.read_int(NODE, 0x603F) == 0x8130
    assert drives.drive(NODE).counters.heartbeat_timeouts >= 1


def test_rpdo_timeout_sends_emcy(rig: Rig) -> None:
    drives, m = rig()
    set_comm(m, NODE, 0x1400, 5, u16(100))
    m.nmt(0x01, NODE)
    wait_until(lambda: drives.drive(NODE).nmt_state == 0x05, what="OPERATIONAL")
    mark = m.mark()
    for _ in range(5):
        m.send(0x200 + NODE, u16(0x06) + i32(0))  # RPDO1 as delivered: controlword + 0x60FF
        time.sleep(0.02)
    emcy = m.wait_frame(0x80 + NODE, mark, match=lambda f: f.data[:2] == b"\x50\x82")
    assert struct.unpack("<HB", bytes(emcy.data[:3])) == (0x8250, 0x11)
    assert drives.drive(NODE).counters.rpdo_timeouts >= 1
    assert drives.drive(NODE).state is State402.READY_TO_SWITCH_ON  # 0x6007 = 0: no motion reaction


def test_error_behaviour_stopped_and_abort_option_fault(rig: Rig) -> None:
    drives, m = rig()
    drive = drives.drive(NODE)
    m.write(NODE, 0x1029, 1, u8(2))  # communication error: STOPPED
    m.write(NODE, 0x6007, 0, i16(1))  # abort connection: fault
    assert m.abort_code(lambda: m.write(NODE, 0x1029, 1, u8(3))) == 0x06090030
    m.write(NODE, 0x1016, 1, u32(MASTER_ID << 16 | 80))
    m.write(NODE, 0x6040, 0, u16(0x06))
    m.nmt(0x01, NODE)
    mark = m.mark()
    m.send(0x700 + MASTER_ID, b"\x05")  # one heartbeat starts the monitoring, then silence
    emcy = m.wait_frame(0x80 + NODE, mark)  # sent before the drive stops
    assert struct.unpack("<HB", bytes(emcy.data[:3])) == (0x8130, 0x11)
    wait_until(lambda: drive.nmt_state == 0x04 and drive.state is State402.FAULT, what="STOPPED, FAULT")


def test_rpdo_of_wrong_length_is_ignored(rig: Rig) -> None:
    drives, m = rig()
    m.nmt(0x01, NODE)
    wait_until(lambda: drives.drive(NODE).nmt_state == 0x05, what="OPERATIONAL")
    mark = m.mark()
    m.send(0x200 + NODE, u16(0x06))  # 2 bytes for a 6-byte mapping
    emcy = m.wait_frame(0x80 + NODE, mark)
    assert struct.unpack("<HB", bytes(emcy.data[:3])) == (0x8210, 0x11)
    assert drives.drive(NODE).state is State402.SWITCH_ON_DISABLED


def test_warning_emcy_mid_run_is_not_a_fault(rig: Rig) -> None:
    drives, m = rig(ForeignParams(NODE, encoder="absolute", warn_after_syncs=20,
                                  enable_delay_s=FAST_ENABLE_S))
    drive: ForeignDrive = drives.drive(NODE)
    csp_setup(m, NODE)
    enable(m, NODE)
    mark = m.mark()
    for _ in range(400):  # 20 SYNCs to the warning, 50 more to its end
        cycle(m, NODE, counts(0.002))
        if len(m.since(mark, 0x80 + NODE)) >= 2:
            break
    last = m.mark()
    cycle(m, NODE, counts(0.002))
    m.wait_frame(0x180 + NODE, last)  # at least one TPDO after the warning's end
    frames = m.since(mark)
    emcys = [k for k, f in enumerate(frames) if f.arbitration_id == 0x80 + NODE]
    assert [struct.unpack("<HB", bytes(frames[k].data[:3])) for k in emcys] == [(0x8120, 0x11), (0, 0)]
    tpdos = [(k, struct.unpack("<H", bytes(f.data[:2]))[0]) for k, f in enumerate(frames)
             if f.arbitration_id == 0x180 + NODE]
    during = [w for k, w in tpdos if emcys[0] < k < emcys[1]]
    after = [w for k, w in tpdos if k > emcys[1]]
    assert during and all(w & 0x80 and w & 0x6F == 0x27 for w in during)  # a warning, still enabled
    assert after and all(not w & 0x80 and w & 0x106F == 0x1027 for w in after)
    assert drive.state is State402.OPERATION_ENABLED and drive.counters.following_errors == 0


# ---------------------------------------------------------------------- manufacturer objects
def test_node_id_and_bitrate_writes_are_recorded(rig: Rig) -> None:
    drives, m = rig()
    drive = drives.drive(NODE)
    assert drive.node_id_written is None and drive.bitrate_written is None
    m.write(NODE, 0x2000, 0, u8(30))
    m.write(NODE, 0x2001, 0, u8(3))
    assert (drive.node_id_written, drive.bitrate_written) == (30, 3)
    assert m.read_int(NODE, 0x1018, 4) == 0x1000 + NODE  # still at its old id until a reset
    mark = m.mark()
    m.nmt(0x81, NODE)
    m.wait_frame(0x700 + 30, mark, match=lambda f: bytes(f.data) == b"\x00")
    assert m.read_int(30, 0x1018, 4) == 0x1000 + 30
    m.node(NODE).sdo.RESPONSE_TIMEOUT = 0.3
    with pytest.raises(canopen.SdoCommunicationError):
        m.read(NODE, 0x1000)  # gone from 21
    assert drives.report()["drives"][str(NODE)]["node_id"] == 30


# ---------------------------------------------------------------------- the runner
def test_peer_runner_comes_up_and_reports_on_sigterm(tmp_path: Path, channel: str) -> None:
    report = tmp_path / "report.json"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "tests/can/foreign_peer.py"), "--interface", "virtual", "--channel",
         channel, "--nodes", "21-26", "--encoder", "absolute", "--report", str(report)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line == f"foreign drives up: nodes 21-26 on virtual:{channel}\n"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read() if proc.stderr else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    drives = json.loads(report.read_text())["drives"]
    assert sorted(drives) == [str(n) for n in range(21, 27)]
    assert all(d["boot_ups"] == 1 and d["node_id_written"] is None for d in drives.values())
