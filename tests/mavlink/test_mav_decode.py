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

from hil.mavlink import coords
from hil.mavlink.coords import G0_M_S2
from hil.mavlink.decode import DROP_REASONS, Drop, Reading, decode

MAV = mavlink2.MAVLink(None, 1, 1)


def wire(msg: Any) -> Any:
    """Through real bytes and back, so float32 rounding is what a feed would see."""
    return MAV.decode(bytearray(msg.pack(MAV)))


def reading(msg: Any) -> Reading:
    r = decode(wire(msg))
    assert isinstance(r, Reading), r
    return r


def dropped(msg: Any) -> str:
    r = decode(wire(msg))
    assert isinstance(r, Drop), r
    return r.reason


def test_attitude_fields_and_units() -> None:
    r = reading(MAV.attitude_encode(1500, 0.1, -0.2, 3.0, 0.01, 0.02, -0.03))
    assert r.vehicle_time_s == pytest.approx(1.5)
    assert r.attitude_rad == pytest.approx((0.1, -0.2, 3.0), abs=1e-6)
    assert r.rates_rad_s == pytest.approx((0.01, 0.02, -0.03), abs=1e-7)


def test_frd_to_flu_flips_y_and_z() -> None:
    assert coords.frd_to_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    # Nose up in NED/FRD is a negative pitch about the platform's left-pointing y.
    assert coords.euler_frd_to_flu((0.1, 0.2, 0.3)) == (0.1, -0.2, -0.3)


def test_gravity_specific_force_signs() -> None:
    # Level: the seat pushes up, which is −z in FRD.
    assert coords.gravity_specific_force((0.0, 0.0, 0.0)) == pytest.approx((0, 0, -G0_M_S2))
    # Nose up: part of the reaction to gravity points forward (pressed into the seat back).
    f = coords.gravity_specific_force((0.0, math.radians(10), 0.0))
    assert f[0] == pytest.approx(G0_M_S2 * math.sin(math.radians(10)))
    # Right wing down: the reaction points left (−y), up the slope.
    f = coords.gravity_specific_force((math.radians(10), 0.0, 1.0))
    assert f[1] == pytest.approx(-G0_M_S2 * math.sin(math.radians(10)))
    assert coords.frd_to_flu(coords.gravity_specific_force((0, 0, 0)))[2] > 0


angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
pitch = st.floats(-1.5, 1.5)


@given(angle, pitch, angle)
def test_quaternion_and_euler_agree(roll: float, p: float, yaw: float) -> None:
    q = coords.euler_to_quaternion(roll, p, yaw)
    r = reading(MAV.attitude_quaternion_encode(10, *q, 0.0, 0.0, 0.0, [0, 0, 0, 0]))
    e = reading(MAV.attitude_encode(10, roll, p, yaw, 0.0, 0.0, 0.0))
    assert r.attitude_rad is not None and e.attitude_rad is not None
    # Compare rotations, not angles: near ±90° pitch roll and yaw trade off.
    v = (0.3, -0.5, 0.8)
    assert coords.body_to_ned(r.attitude_rad, v) == pytest.approx(
        coords.body_to_ned(e.attitude_rad, v), abs=1e-4)


@given(angle, pitch, angle, st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)))
def test_body_and_ned_rotations_are_inverse(roll: float, p: float, yaw: float,
                                            v: tuple[float, float, float]) -> None:
    back = coords.ned_to_body((roll, p, yaw), coords.body_to_ned((roll, p, yaw), v))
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
    assert isinstance(decode(wire(MAV.scaled_imu_encode(3000, 0, 0, -1000, 30000, 0, 0,
                                                               0, 0, 0))), Reading)
    # 11 g in mG fits int16; it is absurd.
    assert dropped(MAV.scaled_imu_encode(3000, 0, 0, -11000, 0, 0, 0, 0, 0, 0)) == "absurd_accel"


def test_sim_state_and_local_position() -> None:
    q = coords.euler_to_quaternion(0.1, 0.05, 1.0)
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
    f = coords.specific_force_from_velocity((0, 0, 0), (10, 0, 0), (10, 0, 0), 0.1)
    assert f == pytest.approx((0, 0, -G0_M_S2))
    # Heading east, accelerating east at 2 m/s²: forward specific force 2.
    f = coords.specific_force_from_velocity((0, 0, math.pi / 2), (0, 10, 0), (0, 10.2, 0), 0.1)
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
    assert reason in DROP_REASONS


def test_limits_themselves_are_accepted() -> None:
    assert isinstance(decode(wire(MAV.attitude_encode(1, math.pi, 1.57, -math.pi,
                                                             34.0, 0, 0))), Reading)
    f = 9.9 * G0_M_S2
    assert isinstance(decode(wire(MAV.highres_imu_encode(
        1, 0, 0, -f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))), Reading)


def test_non_motion_messages_are_not_decoded() -> None:
    assert decode(wire(MAV.heartbeat_encode(1, 3, 0, 0, 4))) is None


# --- the autopilots' other message sets ----------------------------------------------------


@pytest.mark.parametrize("kind", ["SCALED_IMU2", "SCALED_IMU3"])
def test_scaled_imu2_and_3_are_scaled_imu_in_mg_and_mrad(kind: str) -> None:
    encode = getattr(MAV, kind.lower() + "_encode")
    r = reading(encode(4250, 500, -250, -1000, 100, -200, 300, 1, 2, 3))
    assert r.message == kind and r.vehicle_time_s == pytest.approx(4.25)
    assert r.specific_force_m_s2 == pytest.approx((G0_M_S2 / 2, -G0_M_S2 / 4, -G0_M_S2))
    # The gyro is kept as rates (what an AHRS2 attitude lacks), without an attitude.
    assert r.rates_rad_s == pytest.approx((0.1, -0.2, 0.3)) and r.attitude_rad is None
    assert dropped(encode(1, 0, 11000, 0, 0, 0, 0, 0, 0, 0)) == "absurd_accel"


def test_imu_readings_carry_their_gyro() -> None:
    r = reading(MAV.highres_imu_encode(1, 0, 0, -9.81, 0.5, -0.25, 1.0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert r.rates_rad_s == pytest.approx((0.5, -0.25, 1.0)) and r.attitude_rad is None
    s = reading(MAV.scaled_imu_encode(1, 0, 0, -1000, 1500, 0, -30000, 0, 0, 0))
    assert s.rates_rad_s == pytest.approx((1.5, 0.0, -30.0))


def test_raw_imu_is_read_in_ardupilots_scaling() -> None:
    # As ArduPilot's send_raw_imu fills it: accel × 1000/g (mG), gyro × 1000 (mrad/s), µs.
    r = reading(MAV.raw_imu_encode(12_345_678, 100, -200, -1000, 50, 0, -70, 300, 0, 400, 0, 2500))
    assert r.message == "RAW_IMU" and r.vehicle_time_s == pytest.approx(12.345678)
    assert r.specific_force_m_s2 == pytest.approx((0.1 * G0_M_S2, -0.2 * G0_M_S2, -G0_M_S2))
    assert r.rates_rad_s == pytest.approx((0.05, 0.0, -0.07))
    # Another sender's raw counts, level: at 16384 per g (a ±2 g range) 16 g read as mG,
    # refused...
    assert dropped(MAV.raw_imu_encode(1, 0, 0, -16384, 0, 0, 0, 0, 0, 0)) == "absurd_accel"
    # ...but at 4096 per g (±8 g) a plausible 4 g: why RAW_IMU ranks below the scaled IMUs.
    assert isinstance(decode(wire(MAV.raw_imu_encode(1, 0, 0, -4096, 0, 0, 0, 0, 0, 0))),
                      Reading)


def hil_state(t_us: int, q: Any, rates: Any = (0.0, 0.0, 0.0), v_cm_s: Any = (0, 0, 0),
              acc_mg: Any = (0, 0, 0)) -> Any:
    return MAV.hil_state_quaternion_encode(t_us, list(q), *rates, 473_977_000, 85_455_000,
                                           488_000, *v_cm_s, 0, 0, *acc_mg)


def test_hil_state_quaternion_attitude_rates_and_velocity() -> None:
    q = coords.euler_to_quaternion(0.2, -0.1, 2.5)
    r = reading(hil_state(7_000_000, q, (0.01, -0.02, 0.3), (1234, -56, 78), (0, 0, 0)))
    assert r.message == "HIL_STATE_QUATERNION" and r.vehicle_time_s == pytest.approx(7.0)
    assert r.attitude_rad == pytest.approx((0.2, -0.1, 2.5), abs=1e-6)
    assert r.rates_rad_s == pytest.approx((0.01, -0.02, 0.3), abs=1e-7)
    assert r.velocity_ned_m_s == pytest.approx((12.34, -0.56, 0.78))
    # xacc..zacc are not read: PX4 fills them with NED m/s² truncated (0 in a hover),
    # which as mG specific force would be free fall. The feed differentiates velocity.
    assert r.specific_force_m_s2 is None
    assert reading(hil_state(1, q, acc_mg=(32767, -32768, 32767))).specific_force_m_s2 is None
    # A quaternion a little off unit is normalised, as for ATTITUDE_QUATERNION.
    off = reading(hil_state(1, [1.05 * c for c in q]))
    assert off.attitude_rad == pytest.approx((0.2, -0.1, 2.5), abs=1e-6)


def test_ahrs2_is_an_attitude_without_rates_or_time() -> None:
    r = reading(MAV.ahrs2_encode(-0.3, 0.2, -3.1, 120.0, 473_977_000, 85_455_000))
    assert r.message == "AHRS2" and r.vehicle_time_s is None
    assert r.attitude_rad == pytest.approx((-0.3, 0.2, -3.1), abs=1e-6)
    assert r.rates_rad_s is None and r.specific_force_m_s2 is None


@pytest.mark.parametrize(("state", "landed"),
                         [(0, None), (1, True), (2, False), (3, False), (4, False), (5, None),
                          (255, None)])
def test_extended_sys_state_landed(state: int, landed: bool | None) -> None:
    r = reading(MAV.extended_sys_state_encode(0, state))
    assert r.message == "EXTENDED_SYS_STATE" and r.vehicle_time_s is None
    assert r.landed is landed
    assert r.attitude_rad is None and r.specific_force_m_s2 is None


@pytest.mark.parametrize(
    ("build", "reason"),
    [
        (lambda: MAV.scaled_imu2_encode(1, 0, 0, -12000, 0, 0, 0, 0, 0, 0),
         "absurd_accel"),
        (lambda: MAV.scaled_imu3_encode(1, 9000, 0, -6000, 0, 0, 0, 0, 0, 0), "absurd_accel"),
        (lambda: MAV.raw_imu_encode(1, 0, 32767, 0, 0, 0, 0, 0, 0, 0), "absurd_accel"),
        (lambda: hil_state(1, (math.nan, 0, 0, 0)), "nan"),
        (lambda: hil_state(1, (0.5, 0, 0, 0)), "absurd_attitude"),
        (lambda: hil_state(1, (0, 0, 0, 0)), "absurd_attitude"),
        (lambda: hil_state(1, (1, 0, 0, 0), (0.0, math.inf, 0.0)), "nan"),
        (lambda: hil_state(1, (1, 0, 0, 0), (0.0, 0.0, -36.0)), "absurd_rate"),
        (lambda: MAV.ahrs2_encode(math.nan, 0, 0, 0, 0, 0), "nan"),
        (lambda: MAV.ahrs2_encode(0, 0, math.inf, 0, 0, 0), "nan"),
        (lambda: MAV.ahrs2_encode(3.3, 0, 0, 0, 0, 0), "absurd_attitude"),
        (lambda: MAV.ahrs2_encode(0, -1.7, 0, 0, 0, 0), "absurd_attitude"),
    ],
)
def test_new_messages_drop_reasons(build: Any, reason: str) -> None:
    assert dropped(build()) == reason


def test_unused_fields_do_not_drop() -> None:
    # AHRS2's altitude and position are not used, so not checked.
    assert isinstance(decode(wire(MAV.ahrs2_encode(0.1, 0, 0, math.nan, 0, 0))), Reading)


def _turned(att: tuple[float, float, float], w: tuple[float, float, float], dt: float
            ) -> tuple[float, float, float]:
    """``att`` after turning at the constant body rate ``w`` for ``dt``: q ⊗ exp(w dt / 2)."""
    norm = math.sqrt(sum(c * c for c in w))
    angle = norm * dt
    axis = tuple(c / norm for c in w) if norm > 0 else (1.0, 0.0, 0.0)
    dq = (math.cos(angle / 2), *(math.sin(angle / 2) * c for c in axis))
    q = coords.euler_to_quaternion(*att)
    w0, x0, y0, z0 = q
    w1, x1, y1, z1 = dq
    return coords.quaternion_to_euler(
        w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
        w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
        w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1)


@given(angle, pitch, angle, st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5)),
       st.floats(0.02, 0.2))
def test_body_rates_between_recovers_a_constant_rate(roll: float, p: float, yaw: float,
                                                     w: tuple[float, float, float],
                                                     dt: float) -> None:
    # Whatever the attitude, across ±π and near ±90° pitch: the rate that did the turn.
    if math.sqrt(sum(c * c for c in w)) * dt >= math.pi - 0.01:
        return  # more than half a turn is the shorter turn the other way
    after = _turned((roll, p, yaw), w, dt)
    # (Euler angles near ±90° pitch carry ~1e-8 rad of rounding: 1e-5 rad/s is far below
    # any real error, which would be of the size of the rate.)
    assert coords.body_rates_between((roll, p, yaw), after, dt) == pytest.approx(w, abs=1e-5)


def test_body_rates_between_examples() -> None:
    # Level, yawing right through ±π: r = +0.5 rad/s, not −(2π − 0.05)/0.1.
    assert coords.body_rates_between((0, 0, math.pi - 0.025), (0, 0, -math.pi + 0.025), 0.1) \
        == pytest.approx((0.0, 0.0, 0.5), abs=1e-9)
    # Nose up 30°, a yaw-angle rate ψ' shows as p = −ψ' sin θ, r = ψ' cos θ (body axes).
    th = math.radians(30)
    w = coords.body_rates_between((0, th, 0.0), (0, th, 0.01), 0.1)
    assert w == pytest.approx((-0.1 * math.sin(th), 0.0, 0.1 * math.cos(th)), abs=1e-5)
    assert coords.body_rates_between((0.1, 0.2, 0.3), (0.1, 0.2, 0.3), 0.1) == (0.0, 0.0, 0.0)
