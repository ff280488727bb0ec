"""Fuzzing the MAVLink feed over a real loopback socket: random datagrams and messages with
random fields. Nothing raises; whatever the feed passes on is finite and within its bounds."""

from __future__ import annotations

import math
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.mavlink.config import MavlinkConfig
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.sender import MotionSender

G = 9.80665
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
packets = st.lists(st.one_of(
    st.tuples(st.just("raw"), st.binary(min_size=1, max_size=280)),
    st.tuples(st.just("attitude"), st.tuples(*[floats] * 6)),
    st.tuples(st.just("imu"), st.tuples(*[floats] * 6)),
    st.tuples(st.just("heartbeat"), st.integers(1, 255)),
), min_size=1, max_size=25)


@given(packets)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_feed_survives_anything(batch: list[tuple[str, object]]) -> None:
    with MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), clock=time.monotonic) as feed:
        addr = feed.local_address
        assert addr is not None
        sender = MotionSender(f"udpout:127.0.0.1:{addr[1]}", system_id=1)
        try:
            sender.heartbeat()
            t = 0.0
            for kind, v in batch:
                t += 0.01
                if kind == "raw":
                    sender.send_raw(v)  # type: ignore[arg-type]
                elif kind == "attitude":
                    r, p, y, wr, wp, wy = v  # type: ignore[misc]
                    sender.send(sender.mav.attitude_encode(int(t * 1000), r, p, y, wr, wp, wy))
                elif kind == "imu":
                    ax, ay, az, gx, gy, gz = v  # type: ignore[misc]
                    sender.send(sender.mav.highres_imu_encode(
                        int(t * 1e6), ax, ay, az, gx, gy, gz, 0, 0, 0, 0, 0, 0, 0, 0))
                else:
                    sender.heartbeat()
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                s = feed.poll()
                if s is not None:
                    vals = (*s.attitude_rad, *s.rates_rad_s, *s.specific_force_m_s2)
                    assert all(math.isfinite(x) for x in vals)
                    assert all(abs(a) <= math.pi + 1e-9 for a in s.attitude_rad)
                    assert all(abs(f) <= 10 * G + 1e-6 for f in s.specific_force_m_s2)
                time.sleep(0.005)
            assert all(n >= 0 for n in feed.drops.values())
        finally:
            sender.close()
