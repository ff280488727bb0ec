"""Own frames handed back by the interface: matched by content, once each, within the
window; the drives' process drops its own so the group does not hand them out twice.
The virtual bus with receive_own_messages=True echoes as udp_multicast always does."""

from __future__ import annotations

import time
import uuid

import can

from firmware_proto import DriveGroup
from hil.canmaster.echo import ECHO_WINDOW_S, EchoDroppingBus, OwnFrames, key_of


def _msg(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_each_sent_frame_matches_one_echo_only() -> None:
    own = OwnFrames()
    m = _msg(0x201, b"\x0f\x00\x01\x02\x03\x04")
    own.register(key_of(m))
    own.register(key_of(m))  # the same content twice (a held target): two echoes to come
    assert [own.is_echo(m) for _ in range(3)] == [True, True, False]
    assert not own.is_echo(_msg(0x201, b"\x0f\x00\x01\x02\x03\x05"))  # other data: not ours
    assert not own.is_echo(_msg(0x202, b"\x0f\x00\x01\x02\x03\x04"))  # other id
    assert own.echoes == 2


def test_registrations_expire_and_a_failed_send_is_taken_back() -> None:
    clock = _Clock()
    own = OwnFrames(clock)
    old, kept, failed = _msg(0x080, b""), _msg(0x701, b"\x05"), _msg(0x202, bytes(6))
    own.register(key_of(old))
    clock.t += ECHO_WINDOW_S / 2
    own.register(key_of(kept))
    t = own.register(key_of(failed))
    own.unregister(key_of(failed), t)
    clock.t += ECHO_WINDOW_S / 2 + 0.01  # the first is past the window, the second is not
    assert not own.is_echo(old)
    assert not own.is_echo(failed)
    assert own.is_echo(kept)


def test_the_wrapped_bus_returns_only_other_nodes_frames() -> None:
    channel = f"echo-{uuid.uuid4().hex[:12]}"
    bus = EchoDroppingBus(can.Bus(interface="virtual", channel=channel, receive_own_messages=True))
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        ours, theirs = _msg(0x181, b"\x37\x12\x00\x00\x00\x00"), _msg(0x201, b"\x0f\x00\x10\x27\x00\x00")
        bus.send(ours)
        bus.send(ours)
        peer.send(theirs)
        time.sleep(0.05)
        got = bus.recv(0)  # a poll sees the frame behind the two echoes
        assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x201, bytes(theirs.data))
        assert bus.own.echoes == 2
        t0 = time.monotonic()
        assert bus.recv(0.05) is None  # nothing else: the timeout holds
        assert time.monotonic() - t0 >= 0.04
        peer_got = peer.recv(1.0)  # the peer still gets what was sent
        assert peer_got is not None and peer_got.arbitration_id == 0x181
    finally:
        bus.shutdown()
        peer.shutdown()


def test_the_drive_group_no_longer_hears_itself() -> None:
    # Six boot-up messages go out as the group is made; on an echoing interface they came
    # back and were handed to every drive again. Wrapped, nothing of its own comes back.
    for wrap, expect in ((False, 6), (True, 0)):
        channel = f"echo-{uuid.uuid4().hex[:12]}"
        raw = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)
        bus = EchoDroppingBus(raw) if wrap else raw
        try:
            group = DriveGroup(bus, (1, 2, 3, 4, 5, 6))
            time.sleep(0.05)
            group.step(0.0)
            assert group.frames_in == expect
        finally:
            bus.shutdown()
