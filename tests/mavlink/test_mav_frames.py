"""Decoding MAVLink motion messages: frames, units, and every drop reason."""

from __future__ import annotations

import math
import os

os.environ["MAVLINK20"] = "1"

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import all as mavlink2

from hil.mavlink import frames
from hil.mavlink.frames import G0_M_S2, Drop, Reading

MAV = mavlink2.MAVLink(None, 1, 1)


def wire(msg: Any) -> Any:
    """Through real bytes and back, so float32 rounding is what a feed would see."""
    return MAV.decode(bytearray(msg.pack(MAV)))


def reading(msg: Any) -> Reading:
    r = frames.decode(wire(msg))
    assert isinstance(r, Reading), r
    return r


def dropped(msg: Any) -> str:
    r = frames.decode(wire(msg))
    assert isinstance(r, Drop), r
    return r.reason


def test_attitude_fields_and_units() -> None:
    r = reading(MAV.attitude_encode(1500, 0.1, -0.2, 3.0, 0.01, 0.02, -0.03))
    assert r.vehicle_time_s == pytest.approx(1.5)
    assert r.attitude_rad == pytest.approx((0.1, -0.2, 3.0), abs=1e-6)
    assert r.rates_rad_s == pytest.approx((0.01, 0.02, -0.03), abs=1e-7)


def test_frd_to_flu_flips_y_and_z() -> None:
    assert frames.frd_to_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    # Nose up in NED/FRD is a negative pitch about the platform's left-pointing y.
    assert frames.euler_frd_to_flu((0.1, 0.2, 0.3)) == (0.1, -0.2, -0.3)


def test_gravity_specific_force_signs() -> None:
    # Level: the seat pushes up, which is −z in FRD.
    assert frames.gravity_specific_force((0.0, 0.0, 0.0)) == pytest.approx((0, 0, -G0_M_S2))
    # Nose up: part of the reaction to gravity points forward (pressed into the seat back).
    f = frames.gravity_specific_force((0.0, math.radians(10), 0.0))
    assert f[0] == pytest.approx(G0_M_S2 * math.sin(math.radians(10)))
    # Right wing down: the reaction points left (−y), up the slope.
    f = frames.gravity_specific_force((math.radians(10), 0.0, 1.0))
    assert f[1] == pytest.approx(-G0_M_S2 * math.sin(math.radians(10)))
    assert frames.frd_to_flu(frames.gravity_specific_force((0, 0, 0)))[2] > 0


angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
pitch = st.floats(-1.5, 1.5)


@given(angle, pitch, angle)
def test_quaternion_and_euler_agree(roll: float, p: float, yaw: float) -> None:
    q = frames.euler_to_quaternion(roll, p, yaw)
    r = reading(MAV.attitude_quaternion_encode(10, *q, 0.0, 0.0, 0.0, [0, 0, 0, 0]))
    e = reading(MAV.attitude_encode(10, roll, p, yaw, 0.0, 0.0, 0.0))
    assert r.attitude_rad is not None and e.attitude_rad is not None
    # Compare rotations, not angles: near ±90° pitch roll and yaw trade off.
    v = (0.3, -0.5, 0.8)
    assert frames.body_to_ned(r.attitude_rad, v) == pytest.approx(
        frames.body_to_ned(e.attitude_rad, v), abs=1e-4)


@given(angle, pitch, angle, st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)))
def test_body_and_ned_rotations_are_inverse(roll: float, p: float, yaw: float,
                                            v: tuple[float, float, float]) -> None:
    back = frames.ned_to_body((roll, p, yaw), frames.body_to_ned((roll, p, yaw), v))
    assert back == pytest.approx(v, abs=1e-9)


def test_highres_imu_is_specific_force_in_m_s2() -> None:
    r = reading(MAV.highres_imu_encode(2_000_000, 0.5, -0.25, -9.81, 0.1, 0, 0, 0, 0, 0,
                                       1013, 0, 0, 20, 0x3F))
    assert r.vehicle_time_s == pytest.approx(2.0)
    assert r.specific_force_m_s2 == pytest.approx((0.5, -0.25, -9.81), abs=1e-6)


def test_scaled_imu_converts_milli_g_and_mrad() -> None:
    r = reading(MAV.scaled_imu_encode(3000, 1000, -500, -1000, 100, 0, 0, 0, 0, 0))
    assert r.specific_force_m_s2 == pytest.approx((G0_M_S2, -G0_M_S2 / 2, -G0_M_S2))
    # 30 000 mrad/s is 30 rad/s, within a gyro's range; read as rad/s it would be absurd.
    assert isinstance(frames.decode(wire(MAV.scaled_imu_encode(3000, 0, 0, -1000, 30000, 0, 0,
                                                               0, 0, 0))), Reading)
    # 11 g in mG fits int16; it is absurd.
    assert dropped(MAV.scaled_imu_encode(3000, 0, 0, -11000, 0, 0, 0, 0, 0, 0)) == "absurd_accel"


def test_sim_state_and_local_position() -> None:
    q = frames.euler_to_quaternion(0.1, 0.05, 1.0)
    r = reading(MAV.sim_state_encode(*q, 0.1, 0.05, 1.0, 0.2, 0.0, -9.8, 0.01, 0.02, 0.03,
                                     47.0, 8.0, 500.0, 0.0, 0.0, 30.0, 1.0, -0.5))
    assert r.vehicle_time_s is None
    assert r.attitude_rad == pytest.approx((0.1, 0.05, 1.0), abs=1e-6)
    assert r.specific_force_m_s2 == pytest.approx((0.2, 0.0, -9.8), abs=1e-6)
    assert r.velocity_ned_m_s == pytest.approx((30.0, 1.0, -0.5), abs=1e-6)
    p = reading(MAV.local_position_ned_encode(100, 1.0, 2.0, -3.0, 4.0, 5.0, -6.0))
    assert p.velocity_ned_m_s == pytest.approx((4.0, 5.0, -6.0))
    assert p.position_ned_m == pytest.approx((1.0, 2.0, -3.0))


def test_specific_force_from_velocity() -> None:
    # Constant velocity: only the reaction to gravity.
    f = frames.specific_force_from_velocity((0, 0, 0), (10, 0, 0), (10, 0, 0), 0.1)
    assert f == pytest.approx((0, 0, -G0_M_S2))
    # Heading east, accelerating east at 2 m/s²: forward specific force 2.
    f = frames.specific_force_from_velocity((0, 0, math.pi / 2), (0, 10, 0), (0, 10.2, 0), 0.1)
    assert f == pytest.approx((2.0, 0.0, -G0_M_S2), abs=1e-9)


@pytest.mark.parametrize(
    ("build", "reason"),
    [
        (lambda: MAV.attitude_encode(1, math.nan, 0, 0, 0, 0, 0), "nan"),
        (lambda: MAV.attitude_encode(1, 0, 0, 0, math.inf, 0, 0), "nan"),
        (lambda: MAV.attitude_encode(1, 3.3, 0, 0, 0, 0, 0), "absurd_attitude"),
        (lambda: MAV.attitude_encode(1, 0, 0, -3.3, 0, 0, 0), "absurd_attitude"),
        (lambda: MAV.attitude_encode(1, 0, 1.7, 0, 0, 0, 0), "absurd_attitude"),
        (lambda: MAV.attitude_encode(1, 0, 0, 0, 0, 40.0, 0), "absurd_rate"),
        (lambda: MAV.attitude_quaternion_encode(1, 2.0, 0, 0, 0, 0, 0, 0, [0] * 4),
         "absurd_attitude"),
        (lambda: MAV.attitude_quaternion_encode(1, math.nan, 0, 0, 0, 0, 0, 0, [0] * 4), "nan"),
        (lambda: MAV.highres_imu_encode(1, 0, 0, -11 * G0_M_S2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
         "absurd_accel"),
        (lambda: MAV.highres_imu_encode(1, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
         "nan"),
        (lambda: MAV.local_position_ned_encode(1, 0, 0, 0, 5000.0, 0, 0), "absurd_velocity"),
        (lambda: MAV.local_position_ned_encode(1, math.inf, 0, 0, 0, 0, 0), "nan"),
    ],
)
def test_drop_reasons(build: Any, reason: str) -> None:
    assert dropped(build()) == reason
    assert reason in frames.DROP_REASONS


def test_limits_themselves_are_accepted() -> None:
    assert isinstance(frames.decode(wire(MAV.attitude_encode(1, math.pi, 1.57, -math.pi,
                                                             34.0, 0, 0))), Reading)
    f = 9.9 * G0_M_S2
    assert isinstance(frames.decode(wire(MAV.highres_imu_encode(
        1, 0, 0, -f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))), Reading)


def test_non_motion_messages_are_not_decoded() -> None:
    assert frames.decode(wire(MAV.heartbeat_encode(1, 3, 0, 0, 4))) is None
