"""Fuzzing the CAN master with frames from the bus: every kind it decodes (TPDO, EMCY,
heartbeat and boot-up, SDO responses) and the ones it does not but the drives do (NMT,
SYNC, RPDO), with the right and wrong DLC, as remote, error or 29-bit frames, and plain
garbage. Both between the ticks of a run and during the bring-up, where a stray SDO
response lands in the middle of the master's own transfers.

Whatever arrives, the master either goes on or ends in a documented error (a
``BackendError`` at bring-up, a ``DriveFault`` naming a node after its quick stop); no
other exception, and no target outside the stroke is ever sent by the master, by RPDO
or by an SDO write of 0x607A.
"""

from __future__ import annotations

import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster import objects as od
from hil.canmaster.backend import CanBackend
from hil.config import load_config
from hil.errors import BackendError, DriveFault
from hil.geometry import Platform

CONFIG = load_config()
PLATFORM = Platform.from_config(CONFIG)
TOP = round(PLATFORM.stroke_m * 1_000_000)  # the stroke in drive counts (1 count = 1 um)
NODES = st.sampled_from([*CONFIG.can.node_ids, 7, CONFIG.can.master_node_id])


def u16le(v: int) -> bytes:
    return (v & 0xFFFF).to_bytes(2, "little")


def i32le(v: int) -> bytes:
    return (v & 0xFFFFFFFF).to_bytes(4, "little")


def sized(right: st.SearchStrategy[bytes], n: int) -> st.SearchStrategy[bytes]:
    """The kind's own length mostly, sometimes any other DLC."""
    wrong = st.integers(0, 8).filter(lambda k: k != n).flatmap(lambda k: st.binary(min_size=k, max_size=k))
    return st.one_of(right, right, wrong)


ANY_POSITION = st.one_of(st.integers(0, TOP), st.integers(-(2**31), 2**31 - 1),
                         st.sampled_from([-1, TOP + 1, -(2**31), 2**31 - 1]))
statuswords = st.one_of(st.sampled_from([0x1237, 0x0237, 0x0218, 0x2237, 0x0A37, 0x0007, 0x0040]),
                        st.integers(0, 0xFFFF))


def tpdos(positions: st.SearchStrategy[int]) -> st.SearchStrategy[bytes]:
    return st.builds(lambda sw, pos: u16le(sw) + i32le(pos), statuswords, positions)


emcy_codes = st.one_of(st.sampled_from([0x0000, 0x1000, 0x8611, 0x8130, 0x5530, 0xFF00, 0x8100]),
                       st.integers(0, 0xFFFF))
emcy = st.builds(lambda c, reg, mfr: u16le(c) + bytes([reg]) + mfr, emcy_codes, st.integers(0, 255),
                 st.binary(min_size=5, max_size=5))
hb_states = st.one_of(st.sampled_from([od.HB_BOOTUP, od.HB_STOPPED, od.HB_OPERATIONAL,
                                       od.HB_PRE_OPERATIONAL, 0x85, 0x80]), st.integers(0, 255))
sdo_commands = st.one_of(st.sampled_from([0x80, 0x43, 0x47, 0x4B, 0x4F, 0x42, 0x41, 0x60, 0x00, 0x20]),
                         st.integers(0, 255))
nmt = st.builds(lambda c, n: bytes([c, n]),
                st.one_of(st.sampled_from([od.NMT_START, od.NMT_STOP, od.NMT_PRE_OPERATIONAL,
                                           od.NMT_RESET_NODE, od.NMT_RESET_COMMUNICATION]),
                          st.integers(0, 255)),
                st.one_of(st.sampled_from([0, *CONFIG.can.node_ids]), st.integers(0, 255)))


@st.composite
def sdo_response(draw: st.DrawFn, mux: bytes | None = None,
                 positions: st.SearchStrategy[int] = ANY_POSITION) -> bytes:
    """An SDO server's answer: abort, expedited upload, download ack, segmented or garbage;
    for the object asked about (``mux``: index and subindex) or another one."""
    cmd = draw(sdo_commands)
    index = mux if mux is not None and draw(st.booleans()) else draw(st.binary(min_size=3, max_size=3))
    if cmd == 0x80:
        tail = draw(st.one_of(st.sampled_from([0x06020000, 0x06090011, 0x06010002, 0x06070010,
                                               0x06090030, 0x05040001, 0x08000000]),
                              st.integers(0, 2**32 - 1)))
        return bytes([cmd]) + index + i32le(tail)
    data = positions.map(i32le)
    if positions is ANY_POSITION:
        data = st.one_of(data, st.binary(min_size=4, max_size=4))
    return bytes([cmd]) + index + draw(data)


@st.composite
def frames(draw: st.DrawFn, positions: st.SearchStrategy[int] = ANY_POSITION) -> can.Message:
    """One frame from somewhere on the bus; TPDOs and SDO answers claim ``positions``."""
    tpdo = tpdos(positions)
    kind = draw(st.sampled_from(["tpdo", "emcy", "heartbeat", "sdo", "nmt", "sync", "rpdo", "any"]))
    n = draw(NODES)
    cob, data = draw(st.integers(0, 0x7FF)), draw(st.binary(max_size=8))  # "any"
    if kind in ("tpdo", "rpdo"):
        cob = (od.COB_TPDO1 if kind == "tpdo" else od.COB_RPDO1) + n
        data = draw(sized(tpdo, od.PDO_BYTES))
    elif kind == "emcy":
        cob, data = od.COB_EMCY + n, draw(sized(emcy, 8))
    elif kind == "heartbeat":
        cob, data = od.COB_HEARTBEAT + n, draw(sized(hb_states.map(lambda s: bytes([s])), 1))
    elif kind == "sdo":
        cob, data = od.COB_SDO_TX + n, draw(sized(sdo_response(positions=positions), 8))
    elif kind == "nmt":
        cob, data = od.COB_NMT, draw(sized(nmt, 2))
    elif kind == "sync":
        cob, data = od.COB_SYNC, draw(st.binary(max_size=1))
    flavour = draw(st.sampled_from(["plain"] * 5 + ["extended", "remote", "error"]))
    if flavour == "extended" and draw(st.booleans()):
        cob |= draw(st.integers(1, 0x3FFFF)) << 11  # a 29-bit id whose low bits alias ours
    return can.Message(arbitration_id=cob, data=b"" if flavour == "remote" else data,
                       is_extended_id=flavour == "extended", is_remote_frame=flavour == "remote",
                       is_error_frame=flavour == "error", dlc=len(data))


@st.composite
def made_up_answer(draw: st.DrawFn, request: can.Message, positions: st.SearchStrategy[int]
                   ) -> can.Message | None:
    """A reply to the master's frame, as if from the drive it addressed: to an SDO request
    an SDO response, to an RPDO (or a SYNC) a TPDO, to an NMT command a heartbeat."""
    cob, data = request.arbitration_id, bytes(request.data)
    if od.COB_SDO_RX < cob <= od.COB_SDO_RX + 0x7F:
        cob, data = od.COB_SDO_TX + cob - od.COB_SDO_RX, draw(sdo_response(data[1:4], positions))
    elif od.COB_RPDO1 < cob <= od.COB_RPDO1 + 0x7F:
        cob, data = od.COB_TPDO1 + cob - od.COB_RPDO1, draw(tpdos(positions))
    elif cob == od.COB_SYNC:
        cob, data = od.COB_TPDO1 + draw(NODES), draw(tpdos(positions))
    elif cob == od.COB_NMT and len(data) == 2 and 1 <= data[1] <= 0x7F:
        cob, data = od.COB_HEARTBEAT + data[1], bytes([draw(hb_states)])
    else:
        return None
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


@dataclass
class Wire:
    """Around the drives' bus: every frame it received, less the stray ones we sent, is
    what the master sent. Optionally injects a frame of ours just before the drives see
    the master's n-th frame, so it reaches the master ahead of the real answer."""

    inner: can.BusABC
    stray: can.BusABC
    inject: dict[int, can.Message | str] = field(default_factory=dict)
    draw: Any = None  # hypothesis' data.draw, for the made-up answers
    # Or a fixed rule: the stray frame (if any) to send ahead of a given master frame.
    rule: Callable[[can.Message], can.Message | None] | None = None
    seen: list[tuple[int, bytes]] = field(default_factory=list)
    ours: Counter[tuple[int, bytes]] = field(default_factory=Counter)
    pending: Counter[tuple[int, bytes]] = field(default_factory=Counter)
    from_master: int = 0

    def send_stray(self, msg: can.Message) -> None:
        if not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame):
            key = (msg.arbitration_id, bytes(msg.data))
            self.ours[key] += 1
            self.pending[key] += 1
        self.stray.send(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.inner.recv(timeout)
        if msg is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return msg
        key = (msg.arbitration_id, bytes(msg.data))
        self.seen.append(key)
        if self.pending[key] > 0:  # one of ours coming round
            self.pending[key] -= 1
            return msg
        planned = self.inject.pop(self.from_master, None) if self.rule is None else self.rule(msg)
        self.from_master += 1
        if planned == "answer":
            planned = self.draw(made_up_answer(msg, BRING_UP_POSITIONS))
        if isinstance(planned, can.Message):
            self.send_stray(planned)
        return msg

    def shutdown(self) -> None:
        self.inner.shutdown()

    def master_targets(self) -> list[int]:
        """Targets the master sent: RPDO1 and expedited SDO writes of 0x607A:00."""
        left = Counter(self.seen) - self.ours
        out = []
        for (cob, data), k in left.items():
            if od.COB_RPDO1 < cob <= od.COB_RPDO1 + 0x7F and len(data) == od.PDO_BYTES:
                out += [int.from_bytes(data[2:6], "little", signed=True)] * k
            if (od.COB_SDO_RX < cob <= od.COB_SDO_RX + 0x7F and len(data) == 8 and data[0] == 0x23
                    and data[1:4] == bytes([0x7A, 0x60, 0])):
                out += [int.from_bytes(data[4:8], "little", signed=True)] * k
        return out


def backend(channel: str, wires: list[Wire], stray: can.BusABC, **wire: Any) -> CanBackend:
    def wrap(bus: can.BusABC) -> Any:
        wires.append(Wire(bus, stray, **wire))
        return wires[0]

    return CanBackend(CONFIG, PLATFORM, BackendOptions({"channel": channel, "clock": "sim"}),
                      drive_bus_wrap=wrap)


def run_ticks(b: CanBackend, bursts: list[list[can.Message]], wire: Wire | None) -> bool:
    """Enabled: a tick per burst; True if it ended in a DriveFault (after a quick stop)."""
    fb = b.enable()
    # Hold where the drives were enabled, as the run loop would after its guard: inside the
    # stroke, even when a stray TPDO made the measured position a few counts past an end.
    hold = tuple(min(max(s, 0.0), CONFIG.actuator.stroke_m) for s in fb.stroke_m)
    t = 0.0
    for burst in bursts:
        for msg in burst:
            assert wire is not None
            wire.send_stray(msg)
        try:
            b.write(Setpoint(t, hold, (0.0,) * 6, (1000.0,) * 6))
            b.read(t)
        except DriveFault as exc:
            assert exc.node in (*CONFIG.can.node_ids, CONFIG.can.master_node_id)
            assert exc.meaning
            assert any("quick stop of all drives" in e for e in b.summary().get("events", []))
            return True
        t += b.period_s
    return False


@given(st.lists(st.lists(frames(), min_size=1, max_size=12), min_size=1, max_size=4))
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_stray_frames_never_break_the_master(bursts: list[list[can.Message]]) -> None:
    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    wires: list[Wire] = []
    stray = can.Bus(interface="virtual", channel=channel)
    b = backend(channel, wires, stray)
    try:
        b.connect()
        run_ticks(b, bursts, wires[0])
        b.disable()
    finally:
        stray.shutdown()
        b.close()
    assert all(0 <= x <= TOP for x in wires[0].master_targets())


# Found here: the master once sent back, as the enable target, whatever position a TPDO or
# an SDO answer claimed (a stray frame put -5 mm on the wire). Now any position may be
# claimed at bring-up; the master clamps a few counts past an end and refuses the rest.
BRING_UP_POSITIONS = ANY_POSITION

injections = st.dictionaries(
    # The master's n-th frame: about 225 bring the drives up (SDO, NMT), 55 more enable them.
    st.one_of(st.integers(0, 224), st.integers(224, 290)),
    st.one_of(st.just("answer"), st.just("answer"), frames(BRING_UP_POSITIONS)),
    min_size=1, max_size=4,
)


def bring_up(**wire: Any) -> Wire:
    """Connect, enable, three ticks, disable (or a BackendError, one line); the wire."""
    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    wires: list[Wire] = []
    stray = can.Bus(interface="virtual", channel=channel)
    b = backend(channel, wires, stray, **wire)
    try:
        try:
            b.connect()
            run_ticks(b, [[]] * 3, wires[0])
            b.disable()
        except BackendError as exc:  # DriveFault included: refused, one line
            assert str(exc) and "\n" not in str(exc)
    finally:
        stray.shutdown()
        b.close()
    return wires[0]


@given(injections, st.data())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_stray_frames_during_bring_up(plan: dict[int, can.Message | str], data: st.DataObject) -> None:
    wire = bring_up(inject=dict(plan), draw=data.draw)
    assert all(0 <= x <= TOP for x in wire.master_targets()), wire.master_targets()


def stray_once(match: Callable[[can.Message], bool], answer: can.Message
               ) -> tuple[Callable[[can.Message], can.Message | None], list[bool]]:
    """A rule that injects ``answer`` once, on the first frame ``match`` accepts; and a
    list that holds one True once it has."""
    sent: list[bool] = []

    def rule(msg: can.Message) -> can.Message | None:
        if sent or not match(msg):
            return None
        sent.append(True)
        return answer
    return rule, sent


def test_a_stray_tpdo_at_enable_never_becomes_a_target_outside_the_stroke() -> None:
    # Node 1 "operation enabled, following" at -1 um, ahead of the real TPDO of the first
    # enable cycle: the master enables node 1 with target -1 um (RPDO 0x201 0F00FFFFFFFF).
    tpdo1 = can.Message(arbitration_id=od.COB_TPDO1 + 1, is_extended_id=False,
                        data=u16le(0x1237) + i32le(-1))
    rule, sent = stray_once(lambda m: m.arbitration_id == od.COB_RPDO1 + 1, tpdo1)
    wire = bring_up(rule=rule)
    assert sent == [True]  # the stray did go out
    assert all(0 <= x <= TOP for x in wire.master_targets()), min(wire.master_targets())


def test_a_stray_sdo_answer_for_the_position_never_becomes_the_target() -> None:
    # An expedited upload answer "0x6064:00 = -5000" ahead of node 1's own: the master
    # writes 0x607A = -5000 by SDO and sends it by RPDO.
    answer = can.Message(arbitration_id=od.COB_SDO_TX + 1, is_extended_id=False,
                         data=bytes([0x43, 0x64, 0x60, 0x00]) + i32le(-5000))
    rule, sent = stray_once(
        lambda m: m.arbitration_id == od.COB_SDO_RX + 1 and bytes(m.data[1:4]) == b"\x64\x60\x00",
        answer)
    wire = bring_up(rule=rule)
    assert sent == [True]  # the stray did go out
    assert all(0 <= x <= TOP for x in wire.master_targets()), min(wire.master_targets())
