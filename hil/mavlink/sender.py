"""The demo vehicle's MAVLink side: :class:`MotionSender`.

:class:`MotionSender` sends MAVLink as a vehicle would (or as anything else,
for the fault tests): HEARTBEAT as an ArduPilot-like fixed wing, ATTITUDE,
ATTITUDE_QUATERNION, HIGHRES_IMU, and ``send_fault`` mixes in the bad input
the bridge must drop (garbage, CRC errors, NaN, absurd values, backwards
timestamps, another system, unsigned or wrongly signed packets). The tests,
the soak and the fault scenarios use it; it does not depend on the rest of the
bridge.

The flights themselves are in :mod:`hil.mavlink.flights`, the timed loop in
:mod:`hil.mavlink.publish`, the command in ``stewart-hil feed-sim``.
"""

from __future__ import annotations

import os

# MAVLink 2 from the first packet: pymavlink reads this when it is imported.
os.environ["MAVLINK20"] = "1"

import math
import random
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.mavlink.flights import Flight
from hil.mavlink.flights import MotionState as MotionState
from hil.mavlink.frames import (
    G0_M_S2,
    Vec3,
    euler_to_quaternion,
)
from hil.mavlink.profiles import turns_profile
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


class SyntheticFlight(Flight):
    """The ``turns`` profile under its old name and arguments (what the tests fly)."""

    def __init__(self, *, airspeed_m_s: float = 50.0, bank_deg: float = 25.0,
                 turbulence: float = 1.0, seed: int = 1) -> None:
        super().__init__(turns_profile(speed_m_s=airspeed_m_s, bank_deg=bank_deg), seed=seed,
                         turbulence_scale=turbulence)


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

    def local_position_ned(self, t_boot_s: float, pos: Vec3, vel: Vec3) -> Any:
        return self.mav.local_position_ned_encode(int(t_boot_s * 1000), *pos, *vel)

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

