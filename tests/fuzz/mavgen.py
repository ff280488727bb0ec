"""MAVLink 2 packets for the fuzz tests, built with pymavlink's own dialect (not the
project's sender), signed or not, and hypothesis strategies for every motion message
the feed decodes, with plausible, extreme, NaN and infinite field values."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import strategies as st
from pymavlink.dialects.v20 import all as mav2

from hil.mavlink.coords import G0_M_S2, euler_to_quaternion
from hil.mavlink.decode import MOTION_MESSAGES, VehicleSample
from hil.mavlink.feed import MavlinkFeed

KINDS: tuple[str, ...] = ("ATTITUDE", "ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION", "AHRS2",
                          "HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU",
                          "SIM_STATE", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE")
assert set(KINDS) == MOTION_MESSAGES  # a new motion message must be fuzzed too
MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_STATE_ACTIVE = 4
# The sentinel: a valid ATTITUDE with this roll, the newest timestamp, sent last. Once the
# feed returns it, every datagram before it was read (loopback keeps their order).
SENTINEL_ROLL = float(np.float32(0.4321))
SENTINEL_TIME_MS = 2**32 - 1


def f32(x: float) -> float:
    """``x`` as the nearest float32, so hypothesis accepts it as a bound of width 32."""
    return float(np.float32(x))


PI = f32(math.pi)
HALF_PI = f32(math.pi / 2)
# Any float32 at all, and the values at and just past the feed's bounds.
wild = st.one_of(
    st.floats(width=32),
    st.sampled_from([math.nan, math.inf, -math.inf, f32(3.4e38), f32(-3.4e38), 0.0, -0.0,
                     PI, -PI, f32(3.2), HALF_PI, f32(1.58), 35.0, f32(35.01), f32(98.0),
                     f32(98.2), 1000.0, f32(1000.1)]),
)


def inside(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(f32(lo), f32(hi), width=32)


def vec(s: st.SearchStrategy[Any], n: int = 3) -> st.SearchStrategy[tuple[Any, ...]]:
    return st.tuples(*[s] * n)


@st.composite
def unit_quaternions(draw: st.DrawFn, scale: st.SearchStrategy[float]
                     ) -> tuple[float, float, float, float]:
    q = euler_to_quaternion(*draw(vec(st.floats(-math.pi, math.pi))))
    k = draw(scale)
    return (k * q[0], k * q[1], k * q[2], k * q[3])


def fields(dirty: bool) -> dict[str, st.SearchStrategy[tuple[Any, ...]]]:
    """Per motion message, its fields: all plausible (the message is accepted and moves the
    cue), or with any field possibly wild (float32 extremes, NaN, infinities, out of range)."""

    def f(lo: float, hi: float) -> st.SearchStrategy[float]:
        return st.one_of(inside(lo, hi), wild) if dirty else inside(lo, hi)

    angles = st.tuples(f(-math.pi, math.pi), f(-math.pi / 2, math.pi / 2), f(-math.pi, math.pi))
    rates = vec(f(-35.0, 35.0))
    forces = vec(f(-5.5 * G0_M_S2, 5.5 * G0_M_S2))
    velocities = vec(f(-1000.0, 1000.0))
    quats = (st.one_of(unit_quaternions(st.floats(0.85, 1.15)), vec(wild, 4)) if dirty
             else unit_quaternions(st.floats(0.95, 1.05)))
    # mG and mrad/s in int16: the whole range is up to 33 g and 33 rad/s.
    imu = st.integers(-32768, 32767) if dirty else st.integers(-5000, 5000)
    milli_imu = st.tuples(vec(imu), vec(st.integers(-32768, 32767) if dirty
                                        else st.integers(-30000, 30000)))
    int16, int32 = st.integers(-32768, 32767), st.integers(-2**31, 2**31 - 1)
    # cm/s in int16: at most 327 m/s, inside the speed bound; clean ones change by
    # little, so their difference is a plausible acceleration.
    cm_s = int16 if dirty else st.integers(-3000, 3000)
    return {
        "ATTITUDE": st.tuples(angles, rates),
        "ATTITUDE_QUATERNION": st.tuples(quats, rates),
        # quaternion, rates, NED velocity (cm/s), the unused xacc..zacc (mG), lat/lon/alt
        "HIL_STATE_QUATERNION": st.tuples(quats, rates, vec(cm_s), vec(int16), vec(int32)),
        "AHRS2": st.tuples(angles, wild if dirty else inside(-100.0, 5000.0), vec(int32, 2)),
        "HIGHRES_IMU": st.tuples(forces, rates),
        "SCALED_IMU": milli_imu,
        "SCALED_IMU2": milli_imu,
        "SCALED_IMU3": milli_imu,
        "RAW_IMU": milli_imu,
        "SIM_STATE": st.tuples(quats, angles, forces, rates, vec(wild), velocities),
        "LOCAL_POSITION_NED": st.tuples(vec(f(-1e4, 1e4)), velocities),
        # vtol_state, landed_state: any byte at all, or the defined values
        "EXTENDED_SYS_STATE": vec(st.integers(0, 255) if dirty else st.integers(0, 4), 2),
    }


CLEAN, DIRTY = fields(False), fields(True)


@dataclass(frozen=True)
class Motion:
    """One motion message: its kind, its time (ms; None: the stream's own clock) and fields."""

    kind: str
    time_ms: int | None
    fields: tuple[Any, ...]


# Mostly the stream's own clock; sometimes any time at all (backwards, far ahead).
times_ms = st.one_of(st.none(), st.none(), st.none(), st.integers(0, 2**32 - 1))


@st.composite
def motions(draw: st.DrawFn, kinds: tuple[str, ...] = KINDS, dirty: bool | None = None) -> Motion:
    """A motion message; ``dirty`` None: clean or dirty, drawn. Clean ones keep to the
    stream's clock."""
    kind = draw(st.sampled_from(kinds))
    if dirty is None:
        dirty = draw(st.booleans())
    table = DIRTY if dirty else CLEAN
    return Motion(kind, draw(times_ms) if dirty else None, draw(table[kind]))


def encode(mav: Any, m: Motion, t_s: float) -> Any:
    """The pymavlink message for ``m`` at stream time ``t_s`` (when ``m`` has no time)."""
    ms = int(t_s * 1000) if m.time_ms is None else m.time_ms
    f = m.fields
    if m.kind == "ATTITUDE":
        return mav.attitude_encode(ms, *f[0], *f[1])
    if m.kind == "ATTITUDE_QUATERNION":
        return mav.attitude_quaternion_encode(ms, *f[0], *f[1])
    if m.kind == "HIGHRES_IMU":
        return mav.highres_imu_encode(ms * 1000, *f[0], *f[1], 0, 0, 0, 0, 0, 0, 0, 0xFFFF)
    if m.kind in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"):
        return getattr(mav, m.kind.lower() + "_encode")(ms, *f[0], *f[1], 0, 0, 0)
    if m.kind == "RAW_IMU":
        return mav.raw_imu_encode(ms * 1000, *f[0], *f[1], 0, 0, 0)
    if m.kind == "HIL_STATE_QUATERNION":
        q, rates, v, acc, geo = f
        return mav.hil_state_quaternion_encode(ms * 1000, list(q), *rates, *geo, *v, 0, 0, *acc)
    if m.kind == "AHRS2":
        att, alt, latlng = f
        return mav.ahrs2_encode(*att, alt, *latlng)
    if m.kind == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(*f)
    if m.kind == "SIM_STATE":
        q, att, acc, gyro, geo, v = f
        return mav.sim_state_encode(*q, *att, *acc, *gyro, *geo, 1.0, 1.0, *v)
    if m.kind == "LOCAL_POSITION_NED":
        return mav.local_position_ned_encode(ms, *f[0], *f[1])
    raise AssertionError(m.kind)


class Packer:
    """One sender identity (system, component, signing link); packs messages to bytes."""

    def __init__(self, system_id: int, component_id: int = 1, *, key: bytes | None = None,
                 link_id: int = 0) -> None:
        self.mav = mav2.MAVLink(None, system_id, component_id)
        if key is not None:
            self.mav.signing.secret_key = bytes(key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id

    def pack(self, msg: Any, *, stamp: int | None = None, mavlink1: bool = False) -> bytes:
        if stamp is not None:
            self.mav.signing.timestamp = stamp
        return bytes(msg.pack(self.mav, force_mavlink1=mavlink1))

    def heartbeat(self, **kw: Any) -> bytes:
        return self.pack(self.mav.heartbeat_encode(MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                   0, 0, MAV_STATE_ACTIVE), **kw)

    def motion(self, m: Motion, t_s: float, **kw: Any) -> bytes:
        return self.pack(encode(self.mav, m, t_s), **kw)

    def sentinel(self, **kw: Any) -> bytes:
        return self.pack(self.mav.attitude_encode(SENTINEL_TIME_MS, SENTINEL_ROLL, 0, 0, 0, 0, 0),
                         **kw)


class Link:
    """A plain UDP socket on 127.0.0.1 that sends datagrams to the feed under test."""

    def __init__(self, feed: MavlinkFeed) -> None:
        addr = feed.local_address
        assert addr is not None
        self.addr = ("127.0.0.1", addr[1])
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, datagram: bytes) -> None:
        self.sock.sendto(datagram, self.addr)

    def close(self) -> None:
        self.sock.close()


def drain_to_sentinel(feed: MavlinkFeed, on_sample: Callable[[VehicleSample], None],
                      wait_s: float = 5.0) -> None:
    """Poll until the sentinel comes back, passing every sample on; the bound only keeps a
    lost datagram from hanging the test (it then fails here), it is not a timing check."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        s = feed.poll()
        if s is not None:
            on_sample(s)
            if s.attitude_rad[0] == SENTINEL_ROLL:
                return
        time.sleep(0.0005)
    raise AssertionError(f"the sentinel never came back: {feed.summary()}")
