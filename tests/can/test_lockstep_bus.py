"""Lockstep as a bus: what the master sends is answered before send returns while answering is
on; otherwise the drives answer only as their time passes; receiving never waits."""

from __future__ import annotations

import uuid

import can

from hil.canmaster.lockstep import LockstepBus


class EchoDrives:
    """Answers each frame on its bus with the same id + 0x80, when stepped."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.steps: list[float] = []

    def _answer(self) -> None:
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id + 0x80, data=msg.data,
                                      is_extended_id=False))

    def step(self, dt_s: float) -> None:
        self.steps.append(dt_s)
        self._answer()

    def answer_now(self) -> None:
        self.step(0.0)


def _pair() -> tuple[LockstepBus, EchoDrives]:
    channel = f"lockstep-{uuid.uuid4().hex[:8]}"
    master = can.Bus(interface="virtual", channel=channel)
    drives = EchoDrives(can.Bus(interface="virtual", channel=channel))
    return LockstepBus(master, drives), drives


def test_a_frame_sent_while_answering_is_answered_before_send_returns() -> None:
    bus, drives = _pair()
    try:
        bus.send(can.Message(arbitration_id=0x601, data=b"\x40\x00\x10\x00", is_extended_id=False))
        got = bus.recv(timeout=0)
        assert got is not None and got.arbitration_id == 0x681 and drives.steps == [0.0]
        assert bus.time_s == 0.0  # no time passed
    finally:
        bus.shutdown()
        drives.bus.shutdown()


def test_in_the_run_answers_come_only_as_time_passes_and_recv_never_waits() -> None:
    bus, drives = _pair()
    try:
        bus.answer_sends = False
        bus.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))  # a SYNC
        assert bus.recv(timeout=5.0) is None and drives.steps == []  # returns at once
        bus.advance(0.02)
        got = bus.recv(timeout=0)
        assert got is not None and got.arbitration_id == 0x100
        assert drives.steps == [0.02] and bus.time_s == 0.02
    finally:
        bus.shutdown()
        drives.bus.shutdown()
