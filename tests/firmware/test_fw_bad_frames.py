"""Bad frames never crash or wedge a drive: ignored, aborted or counted."""

from __future__ import annotations

import uuid

import can
from hypothesis import given
from hypothesis import strategies as st

from firmware_proto import DriveCore, DriveGroup, Nmt, frames
from firmware_proto.frames import FLAG_EXT, FLAG_RTR, Frame

IGNORED, BAD_DLC, ABORTS = (0x2100, 2), (0x2100, 3), (0x2100, 4)


def _up(core: DriveCore) -> None:
    core.pop_tx()


def test_each_kind_of_bad_frame() -> None:
    core = DriveCore(1)
    _up(core)
    core.rx(Frame(0x601, bytes([0x40, 0x00, 0x10])))  # SDO with DLC 3
    core.rx(Frame(0x000, b"\x01"))  # NMT with DLC 1
    assert core.read(*BAD_DLC) == 2
    core.rx(Frame(0x080, b"\x00\x00"))  # SYNC: not consumed in PRE-OPERATIONAL
    core.rx(frames.nmt(frames.NMT_START, 9))  # NMT for another node
    core.rx(Frame(0x6FF, bytes(8)))  # unknown COB-ID
    core.rx(Frame(0x601, bytes(8), FLAG_RTR))
    core.rx(Frame(0x601, bytes(8), FLAG_EXT))
    assert core.read(*IGNORED) == 5
    assert core.pop_tx() == []
    assert core.nmt_state == Nmt.PRE_OPERATIONAL
    core.rx(frames.sdo_upload(1, 0x5555, 0))
    (answer,) = core.pop_tx()
    assert frames.sdo_abort_code(answer) == 0x06020000
    assert core.read(*ABORTS) == 1


frame_st = st.builds(
    Frame,
    cob_id=st.one_of(st.sampled_from([0x000, 0x080, 0x081, 0x181, 0x201, 0x581, 0x601, 0x701, 0x77F]),
                     st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)),
    data=st.binary(max_size=12),
    flags=st.sampled_from([0, 0, 0, FLAG_EXT, FLAG_RTR]),
)


@given(st.lists(st.tuples(frame_st, st.integers(0, 50_000)), max_size=60))
def test_random_frames_never_wedge(script: list[tuple[Frame, int]]) -> None:
    core = DriveCore(1)
    for frame, dt in script:
        if frame.cob_id == 0 and frame.data[:1] in (b"\x81", b"\x82"):
            continue  # a reset would hide wedging behind a fresh start
        core.rx(frame)
        core.process(dt)
        for out in core.pop_tx():
            assert 0 <= len(out.data) <= 8 and out.cob_id <= 0x7FF
    core.rx(frames.nmt(frames.NMT_PRE_OPERATIONAL, 0))
    core.pop_tx()
    core.rx(frames.sdo_upload(1, 0x1000, 0))
    (answer,) = core.pop_tx()
    assert answer == Frame(0x581, bytes([0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]))


def test_garbage_on_the_bus_reaches_a_group() -> None:
    channel = f"fw-bad-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as drives_bus, \
            can.Bus(interface="virtual", channel=channel) as master:
        group = DriveGroup(drives_bus, nodes=[1, 2], loopback=False)
        master.send(can.Message(arbitration_id=0x601, data=[0x40, 0, 0x10], is_extended_id=False))
        master.send(can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=8, is_extended_id=False))
        master.send(can.Message(arbitration_id=0x1ABCDEF, data=bytes(8), is_extended_id=True))
        master.send(can.Message(is_error_frame=True))
        group.step(0.001)
        assert group.drives[1].core.read(*BAD_DLC) == 1
        assert group.drives[1].core.read(*IGNORED) == 2
        assert group.drives[2].core.read(*IGNORED) == 3  # the SDO was for node 1
        master.send(can.Message(arbitration_id=0x602, data=frames.sdo_upload(2, 0x1018, 9).data,
                                is_extended_id=False))
        group.step(0.001)
        reply = [m for m in iter(lambda: master.recv(0.01), None) if m.arbitration_id == 0x582]
        assert len(reply) == 1
        assert frames.sdo_abort_code(Frame(0x582, bytes(reply[0].data))) == 0x06090011
