"""A synthetic vehicle on MAVLink, to try ``stewart-hil follow`` without a simulator.

``python -m hil.mavlink.sender`` publishes a light aircraft flying alternating
coordinated turns with throttle changes and turbulence, as ATTITUDE,
ATTITUDE_QUATERNION and HIGHRES_IMU at ``--rate`` Hz plus a 1 Hz HEARTBEAT
(an ArduPilot-like fixed-wing autopilot). ``--fault`` mixes in the bad input
the bridge must drop (garbage, CRC errors, NaN, absurd values, backwards
timestamps, another system, unsigned or wrongly signed packets).

The :class:`MotionSender` class is what the tests, the demo and the soak use;
it does not depend on the rest of the bridge.
"""

from __future__ import annotations

import os

# MAVLink 2 from the first packet: pymavlink reads this when it is imported.
os.environ["MAVLINK20"] = "1"

import argparse
import math
import random
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.mavlink.frames import (
    G0_M_S2,
    Vec3,
    euler_to_quaternion,
    ned_to_body,
)
from hil.mavlink.signing import wall_ticks

MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_STATE_ACTIVE = 4

FAULTS = (
    "garbage",
    "crc",
    "nan",
    "absurd_attitude",
    "absurd_accel",
    "time_backwards",
    "other_system",
    "unsigned",
    "bad_signature",
)


@dataclass(frozen=True)
class MotionState:
    """The synthetic vehicle at one instant, in MAVLink frames."""

    attitude_rad: Vec3  # roll, pitch, yaw (ZYX, NED)
    rates_rad_s: Vec3  # body FRD
    specific_force_m_s2: Vec3  # body FRD
    velocity_ned_m_s: Vec3


def _smooth(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * (3 - 2 * u)


class SyntheticFlight:
    """Alternating coordinated turns (±25° bank), throttle pulses and turbulence.

    Deterministic for a given ``seed``; ``step(dt)`` integrates heading and speed.
    """

    CYCLE_S = 24.0

    def __init__(self, *, airspeed_m_s: float = 50.0, bank_deg: float = 25.0,
                 turbulence: float = 1.0, seed: int = 1) -> None:
        self.t = 0.0
        self.speed = airspeed_m_s
        self.heading = 0.0
        self.bank = math.radians(bank_deg)
        self.turbulence = turbulence
        rng = random.Random(seed)
        # Incommensurate sines: turbulence that never quite repeats.
        self._gusts = [(rng.uniform(0.3, 3.0), rng.uniform(0, 2 * math.pi)) for _ in range(5)]

    def _roll(self, t: float) -> tuple[float, float]:
        """Bank angle and its rate: roll in over 4 s, hold 6 s, out over 4 s, level 10 s."""
        c = t % self.CYCLE_S
        sign = 1.0 if int(t // self.CYCLE_S) % 2 == 0 else -1.0
        if c < 4:
            u, du = c / 4, 0.25
        elif c < 10:
            return sign * self.bank, 0.0
        elif c < 14:
            u, du = 1 - (c - 10) / 4, -0.25
        else:
            return 0.0, 0.0
        return sign * self.bank * _smooth(u), sign * self.bank * 6 * u * (1 - u) * du

    def _surge(self, t: float) -> float:
        """Along-track acceleration: a throttle pulse in each level leg."""
        c = t % self.CYCLE_S
        return 1.5 * math.sin(math.pi * (c - 15) / 6) if 15 <= c < 21 else 0.0

    def _gust(self, t: float, k: int) -> float:
        w, ph = self._gusts[k]
        return self.turbulence * math.sin(w * t + ph)

    def step(self, dt_s: float) -> MotionState:
        self.t += dt_s
        t = self.t
        roll, roll_rate = self._roll(t)
        pitch = math.radians(2.0) + 0.01 * self._gust(t, 0)
        pitch_rate = 0.01 * self._gusts[0][0] * self.turbulence * math.cos(
            self._gusts[0][0] * t + self._gusts[0][1])
        yaw_rate = G0_M_S2 * math.tan(roll) / self.speed  # coordinated turn
        self.heading = math.atan2(math.sin(self.heading + yaw_rate * dt_s),
                                  math.cos(self.heading + yaw_rate * dt_s))
        surge = self._surge(t)
        self.speed += surge * dt_s
        att = (roll + 0.02 * self._gust(t, 1), pitch, self.heading)
        sr, cr = math.sin(att[0]), math.cos(att[0])
        sp, cp = math.sin(pitch), math.cos(pitch)
        p = roll_rate - yaw_rate * sp
        q = pitch_rate * cr + yaw_rate * sr * cp
        r = -pitch_rate * sr + yaw_rate * cr * cp
        ch, sh = math.cos(self.heading), math.sin(self.heading)
        centripetal = self.speed * yaw_rate
        heave = 0.8 * self._gust(t, 2) + 0.3 * self._gust(t, 3)
        a_ned = (surge * ch - centripetal * sh, surge * sh + centripetal * ch, -heave)
        f = ned_to_body(att, (a_ned[0], a_ned[1], a_ned[2] - G0_M_S2))
        v_ned = (self.speed * ch, self.speed * sh, 0.0)
        return MotionState(att, (p, q, r), f, v_ned)


class MotionSender:
    """Sends MAVLink as a vehicle (or as anything else, for the fault tests)."""

    def __init__(
        self,
        connection: str,
        *,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            connection, source_system=system_id, source_component=component_id
        )
        self.mav: Any = mavlink2.MAVLink(self.conn, system_id, component_id)
        self._wall_clock = wall_clock
        self.signing_key = signing_key
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
        self._parser: Any = mavlink2.MAVLink(None, 255, 0)
        self._parser.robust_parsing = True
        self.sent = 0
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.conn.close()

    def __enter__(self) -> MotionSender:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- sending ---------------------------------------------------------------

    def pack(self, msg: Any, *, signed: bool | None = None, key: bytes | None = None,
             system_id: int | None = None) -> bytes:
        """Encode one message; ``signed``/``key``/``system_id`` override this sender's own."""
        mav = self.mav
        saved = (mav.signing.secret_key, mav.signing.sign_outgoing, mav.srcSystem)
        try:
            if key is not None:
                mav.signing.secret_key = key
            if signed is not None:
                mav.signing.sign_outgoing = signed and mav.signing.secret_key is not None
            if system_id is not None:
                mav.srcSystem = system_id
            if mav.signing.sign_outgoing:
                mav.signing.timestamp = max(mav.signing.timestamp,
                                            wall_ticks(self._wall_clock()))
            buf = bytes(msg.pack(mav))
            mav.seq = (mav.seq + 1) % 256
        finally:
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.srcSystem = saved
        return buf

    def send(self, msg: Any, **overrides: Any) -> None:
        self.send_raw(self.pack(msg, **overrides))

    def send_raw(self, data: bytes) -> None:
        self.conn.write(data)
        self.sent += 1

    def heartbeat(self, **overrides: Any) -> None:
        self.send(self.mav.heartbeat_encode(MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            0, 0, MAV_STATE_ACTIVE), **overrides)

    def attitude(self, t_boot_s: float, att: Vec3, rates: Vec3) -> Any:
        return self.mav.attitude_encode(int(t_boot_s * 1000), *att, *rates)

    def attitude_quaternion(self, t_boot_s: float, att: Vec3, rates: Vec3) -> Any:
        q = euler_to_quaternion(*att)
        return self.mav.attitude_quaternion_encode(int(t_boot_s * 1000), *q, *rates,
                                                   [0.0, 0.0, 0.0, 0.0])

    def highres_imu(self, t_boot_s: float, f: Vec3, gyro: Vec3) -> Any:
        return self.mav.highres_imu_encode(int(t_boot_s * 1e6), *f, *gyro, 0.0, 0.0, 0.0,
                                           1013.25, 0.0, 0.0, 15.0, 0x3F)

    def send_state(self, t_boot_s: float, s: MotionState, *, quaternion: bool = False,
                   imu: bool = True) -> None:
        """One sample: ATTITUDE (or ATTITUDE_QUATERNION) and, with ``imu``, HIGHRES_IMU."""
        if quaternion:
            self.send(self.attitude_quaternion(t_boot_s, s.attitude_rad, s.rates_rad_s))
        else:
            self.send(self.attitude(t_boot_s, s.attitude_rad, s.rates_rad_s))
        if imu:
            self.send(self.highres_imu(t_boot_s, s.specific_force_m_s2, s.rates_rad_s))

    def send_fault(self, fault: str, t_boot_s: float, rng: random.Random) -> None:
        """One packet of the named bad input (see ``FAULTS``)."""
        level: Vec3 = (0.0, 0.0, 0.0)
        if fault == "garbage":
            # No 0xFD/0xFE so the junk cannot pass for the start of a packet.
            junk = bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
                         for _ in range(rng.randint(1, 64)))
            self.send_raw(junk)
        elif fault == "crc":
            buf = bytearray(self.pack(self.attitude(t_boot_s, level, level)))
            buf[12] ^= 0x5A  # inside the payload: the checksum no longer matches
            self.send_raw(bytes(buf))
        elif fault == "nan":
            self.send(self.attitude(t_boot_s, (math.nan, 0.0, 0.0), level))
        elif fault == "absurd_attitude":
            self.send(self.attitude(t_boot_s, (4.0, 0.0, 0.0), level))
        elif fault == "absurd_accel":
            self.send(self.highres_imu(t_boot_s, (0.0, 0.0, -15 * G0_M_S2), level))
        elif fault == "time_backwards":
            self.send(self.attitude(max(0.0, t_boot_s - 5.0), level, level))
        elif fault == "other_system":
            self.send(self.attitude(t_boot_s, (0.3, 0.3, 0.0), level), system_id=77)
        elif fault == "unsigned":
            self.send(self.attitude(t_boot_s, (0.3, 0.3, 0.0), level), signed=False)
        elif fault == "bad_signature":
            self.send(self.attitude(t_boot_s, (0.3, 0.3, 0.0), level), key=bytes(32),
                      signed=True)
        else:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")

    # --- receiving -------------------------------------------------------------

    def receive(self) -> list[Any]:
        """Every message waiting for us (e.g. the bridge's HEARTBEATs), non-blocking."""
        out: list[Any] = []
        while True:
            try:
                data = self.conn.recv(4096)
            except OSError:
                break
            if not data:
                break
            out.extend(m for m in self._parser.parse_buffer(bytearray(data)) or ()
                       if m.get_type() != "BAD_DATA")
        return out


def run(sender: MotionSender, *, rate_hz: float, duration_s: float, faults: Sequence[str],
        fault_rate_hz: float, quaternion: bool, imu: bool, seed: int,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep) -> int:
    """Publish until ``duration_s`` (0: forever); returns the number of samples sent."""
    flight = SyntheticFlight(seed=seed)
    rng = random.Random(seed)
    period = 1.0 / rate_hz
    start = clock()
    next_tick = start
    next_heartbeat = start
    samples = 0
    while duration_s <= 0 or clock() - start < duration_s:
        now = clock()
        if now >= next_heartbeat:
            sender.heartbeat()
            next_heartbeat += 1.0
        state = flight.step(period)
        t_boot = now - start
        sender.send_state(t_boot, state, quaternion=quaternion, imu=imu)
        samples += 1
        if faults and rng.random() < fault_rate_hz * period:
            sender.send_fault(rng.choice(list(faults)), t_boot, rng)
        sender.receive()  # keep our socket drained of the bridge's heartbeats
        next_tick += period
        delay = next_tick - clock()
        if delay > 0:
            sleep(delay)
        elif delay < -1.0:
            next_tick = clock()  # fell far behind (suspended): do not burst to catch up
    return samples


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.mavlink.sender", description=__doc__)
    parser.add_argument("--connection", default="udpout:127.0.0.1:14550",
                        help="pymavlink connection to send on (default %(default)s)")
    parser.add_argument("--rate", type=float, default=50.0, help="samples per second")
    parser.add_argument("--duration", type=float, default=0.0, help="seconds, 0 = forever")
    parser.add_argument("--system-id", type=int, default=1)
    parser.add_argument("--component-id", type=int, default=1)
    parser.add_argument("--signing-key", metavar="FILE",
                        help="sign with this key (32 raw bytes or 64 hex digits)")
    parser.add_argument("--fault", action="append", choices=FAULTS, default=[],
                        help="mix in this bad input (repeatable)")
    parser.add_argument("--fault-rate", type=float, default=2.0, help="faults per second")
    parser.add_argument("--quaternion", action="store_true",
                        help="send ATTITUDE_QUATERNION instead of ATTITUDE")
    parser.add_argument("--no-imu", action="store_true", help="do not send HIGHRES_IMU")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error("--rate must be > 0")
    key = None
    if args.signing_key:
        from hil.errors import InputError
        from hil.mavlink.signing import load_signing_key

        try:
            key = load_signing_key(args.signing_key)
        except InputError as exc:
            parser.error(str(exc))
    with MotionSender(args.connection, system_id=args.system_id,
                      component_id=args.component_id, signing_key=key) as sender:
        try:
            n = run(sender, rate_hz=args.rate, duration_s=args.duration, faults=args.fault,
                    fault_rate_hz=args.fault_rate, quaternion=args.quaternion,
                    imu=not args.no_imu, seed=args.seed)
        except KeyboardInterrupt:
            return 0
    print(f"sent {n} samples", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
