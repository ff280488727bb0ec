"""Fuzzing the CAN master with frames from the bus: any id, any bytes, between the ticks.

Whatever arrives, the master either goes on or ends in a documented fault (a
``DriveFault`` naming a node) after its quick stop; no other exception, and no
setpoint outside the stroke is ever sent.
"""

from __future__ import annotations

import uuid
from typing import Any

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster.backend import CanBackend
from hil.config import load_config
from hil.errors import DriveFault
from hil.geometry import Platform

IDS = st.one_of(
    st.sampled_from([0x000, 0x080] + [b + n for b in (0x80, 0x180, 0x200, 0x580, 0x600, 0x700)
                                      for n in range(1, 8)]),
    st.integers(0, 0x7FF),
)
FRAMES = st.lists(st.tuples(IDS, st.binary(max_size=8), st.booleans()), min_size=1, max_size=12)


class _Recording:
    """Around the drives' bus: every RPDO target the master put on the wire."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.targets: list[int] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.inner.recv(timeout)
        if msg is not None and 0x201 <= msg.arbitration_id <= 0x206 and len(msg.data) == 6:
            self.targets.append(int.from_bytes(msg.data[2:6], "little", signed=True))
        return msg

    def shutdown(self) -> None:
        self.inner.shutdown()


@given(st.lists(FRAMES, min_size=1, max_size=4))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_stray_frames_never_break_the_master(bursts: list[list[tuple[int, bytes, bool]]]) -> None:
    config = load_config()
    platform = Platform.from_config(config)
    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    rec: list[_Recording] = []

    def wrap(bus: can.BusABC) -> Any:
        rec.append(_Recording(bus))
        return rec[0]

    b = CanBackend(config, platform, BackendOptions(
        {"channel": channel, "clock": "sim", "drive_bus_wrap": wrap}))
    stray = can.Bus(interface="virtual", channel=channel)
    try:
        b.connect()
        fb = b.enable()
        t = 0.0
        faulted = False
        for burst in bursts:
            for cob, data, ext in burst:
                stray.send(can.Message(arbitration_id=cob, data=data, is_extended_id=ext))
            try:
                b.write(Setpoint(t, fb.stroke_m, (0.0,) * 6, (1000.0,) * 6))
                b.read()
            except DriveFault as exc:
                assert exc.node in (*config.can.node_ids, config.can.master_node_id)
                assert exc.meaning
                faulted = True
                break
            t += b.period_s
        if faulted:
            assert any("quick stop of all drives" in e for e in b.summary().get("events", []))
        b.disable()
    finally:
        stray.shutdown()
        b.close()
    top = round(platform.stroke_m * 1_000_000)
    assert all(0 <= x <= top for x in rec[0].targets)
