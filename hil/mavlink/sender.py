"""The demo vehicle's MAVLink side: :class:`MotionSender`.

:class:`MotionSender` sends MAVLink as a vehicle would (or as anything else,
for the fault tests): HEARTBEAT as an ArduPilot-like fixed wing, ATTITUDE,
ATTITUDE_QUATERNION, HIGHRES_IMU, and ``send_fault`` mixes in the bad input
the bridge must drop (garbage, CRC errors, NaN, absurd values, backwards
timestamps, another system, unsigned or wrongly signed packets). The tests,
the soak and the fault scenarios use it; it does not depend on the rest of the
bridge.

For ``feed-sim --like ardupilot|px4`` it also has what those autopilots send:
:func:`encode_vehicle_message` (each message from one :class:`Snapshot` of the
flight, in the sender's own units and quirks) and :class:`TcpServerLink`, the TCP
port a SITL serves (one ground station at a time).

The flights themselves are in :mod:`hil.mavlink.flights`, the timed loops in
:mod:`hil.mavlink.publish`, what is streamed when in :mod:`hil.mavlink.vehiclelike`,
the command in ``stewart-hil feed-sim``.
"""

from __future__ import annotations

import os

# MAVLink 2 from the first packet: pymavlink reads this when it is imported.
os.environ["MAVLINK20"] = "1"

import math
import random
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol

from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.mavlink import vehiclelike as vl
from hil.mavlink.coords import G0_M_S2, Vec3, body_to_ned, euler_to_quaternion, ned_to_body
from hil.mavlink.flights import Flight
from hil.mavlink.flights import MotionState as MotionState
from hil.mavlink.profiles import turns_profile
from hil.mavlink.signing import wall_ticks

MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_VTOL_STATE_UNDEFINED = 0
# base_mode: custom mode, guided (auto), stabilised, armed.
_BASE_MODE_ARMED_AUTO = 1 | 8 | 16 | 128
# custom_mode: ArduPlane's AUTO (10); PX4's main mode AUTO (4) << 16 | sub mode MISSION (4) << 24.
_CUSTOM_MODE = {"ardupilot": 10, "px4": (4 << 16) | (4 << 24)}
# Where each SITL puts its vehicle by default (lat, lon in degrees, altitude AMSL in m):
# ArduPilot's CMAC field, PX4's Zurich.
HOMES: dict[str, tuple[float, float, float]] = {
    "ardupilot": (-35.363261, 149.165230, 584.0),
    "px4": (47.397742, 8.545594, 488.0),
}
_EARTH_RADIUS_M = 6378137.0
# A plausible magnetic field (NED, milligauss) for the magnetometer fields.
_EARTH_FIELD_MGAUSS: Vec3 = (220.0, 50.0, -480.0)
_IMU_TEMPERATURE_CDEG = 4500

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
        connection: str | Link,
        *,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        # A connection string goes to pymavlink; a Link (TcpServerLink) is used as it is.
        self.conn: Any = (
            mavutil.mavlink_connection(connection, source_system=system_id,
                                       source_component=component_id)
            if isinstance(connection, str) else connection
        )
        self.mav: Any = mavlink2.MAVLink(self.conn, system_id, component_id)
        self._wall_clock = wall_clock
        self.signing_key = signing_key
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
        self._parser: Any = self._new_parser()
        self._peer = getattr(self.conn, "connections", 0)
        self.sent = 0
        self.dropped = 0  # packets the link would not take (a stalled TCP peer)
        self._closed = False

    @staticmethod
    def _new_parser() -> Any:
        parser = mavlink2.MAVLink(None, 255, 0)
        parser.robust_parsing = True
        return parser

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

    def send(self, msg: Any, **overrides: Any) -> bool:
        return self.send_raw(self.pack(msg, **overrides))

    def send_raw(self, data: bytes) -> bool:
        """Write one packet; False when the link refused it (nobody connected, or a
        TCP peer that stopped reading). pymavlink's own connections always take it."""
        if self.conn.write(data) is False:
            self.dropped += 1
            return False
        self.sent += 1
        return True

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
            peer = getattr(self.conn, "connections", 0)
            if peer != self._peer:
                # A new TCP peer: a packet the last one left half-sent must not be
                # completed with the new one's bytes.
                self._peer = peer
                self._parser = self._new_parser()
            if not data:
                break
            out.extend(m for m in self._parser.parse_buffer(bytearray(data)) or ()
                       if m.get_type() != "BAD_DATA")
        return out



# --- feed-sim --like: what ArduPilot and PX4 send ----------------------------------------


@dataclass(frozen=True)
class Snapshot:
    """The vehicle at one instant, as ``encode_vehicle_message`` needs it."""

    like: str  # "ardupilot" or "px4": whose units and quirks
    boot_s: float  # time since the autopilot booted
    state: MotionState
    on_ground: bool
    unix_s: float  # the wall clock, for SYSTEM_TIME


def _i16(v: float) -> int:
    # C's float-to-int conversion truncates; the fields are int16.
    return max(-32768, min(32767, int(v)))


def _milli(v: Vec3, scale: float) -> tuple[int, int, int]:
    return (_i16(v[0] * scale), _i16(v[1] * scale), _i16(v[2] * scale))


def _isa(alt_m: float) -> tuple[float, float, float]:
    """International standard atmosphere below 11 km: pressure (Pa), temperature (K),
    density (kg/m³)."""
    temp = 288.15 - 0.0065 * alt_m
    press = 101325.0 * (temp / 288.15) ** 5.25588
    return press, temp, press / (287.05 * temp)


def encode_vehicle_message(mav: Any, msg_id: int, snap: Snapshot) -> Any:
    """One message of ``feed-sim --like`` from the flight at ``snap``, as ``snap.like``'s
    autopilot fills it (pymavlink message object, not yet packed).

    Units as the senders use them (and the feed's decoders read them):
    RAW_IMU, SCALED_IMU/2/3 in mG and mrad/s, body FRD (ArduPilot's RAW_IMU has
    that scaling too, not raw counts: GCS_MAVLINK::send_raw_imu); SIM_STATE and
    SIMSTATE x/y/zacc in m/s², the body's specific force, as ArduPilot's SITL fills
    them (SIM::sim_state_send; its lat/lon floats carry degrees × 1e7, as there);
    HIL_STATE_QUATERNION as PX4's stream fills it: velocities in cm/s and, in
    x/y/zacc, the local position's NED acceleration in m/s² truncated to an integer
    (the message defines mG; PX4 does otherwise and the feed does not read them).
    """
    s, like = snap.state, snap.like
    boot_ms = int(snap.boot_s * 1000)
    att, rates, f, vel = s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2, s.velocity_ned_m_s
    pos = s.position_ned_m or (0.0, 0.0, 0.0)
    home_lat, home_lon, home_alt = HOMES[like]
    lat = home_lat + math.degrees(pos[0] / _EARTH_RADIUS_M)
    lon = home_lon + math.degrees(pos[1] / (_EARTH_RADIUS_M * math.cos(math.radians(home_lat))))
    lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)
    alt = home_alt - pos[2]
    speed = math.hypot(vel[0], vel[1])
    acc_mg = _milli(f, 1000.0 / G0_M_S2)
    gyro_mrad = _milli(rates, 1000.0)
    mag = _milli(ned_to_body(att, _EARTH_FIELD_MGAUSS), 1.0)
    if msg_id == vl.HEARTBEAT:
        autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA if like == "ardupilot" else MAV_AUTOPILOT_PX4
        # Both report STANDBY while on the ground and ACTIVE once flying.
        status = MAV_STATE_STANDBY if snap.on_ground else MAV_STATE_ACTIVE
        return mav.heartbeat_encode(MAV_TYPE_FIXED_WING, autopilot, _BASE_MODE_ARMED_AUTO,
                                    _CUSTOM_MODE[like], status)
    if msg_id == vl.ATTITUDE:
        return mav.attitude_encode(boot_ms, *att, *rates)
    if msg_id == vl.ATTITUDE_QUATERNION:
        return mav.attitude_quaternion_encode(boot_ms, *euler_to_quaternion(*att), *rates,
                                              [0.0, 0.0, 0.0, 0.0])
    if msg_id == vl.LOCAL_POSITION_NED:
        return mav.local_position_ned_encode(boot_ms, *pos, *vel)
    if msg_id == vl.GLOBAL_POSITION_INT:
        return mav.global_position_int_encode(
            boot_ms, lat_e7, lon_e7, round(alt * 1000), round(-pos[2] * 1000),
            *(_i16(v * 100) for v in vel), round(math.degrees(att[2]) % 360 * 100) % 36000)
    if msg_id == vl.HIGHRES_IMU:
        press, _, _ = _isa(alt)
        return mav.highres_imu_encode(int(snap.boot_s * 1e6), *f, *rates,
                                      *(m * 1e-3 for m in mag), press / 100.0, 0.0, alt,
                                      _IMU_TEMPERATURE_CDEG / 100.0, 0x1FFF)
    if msg_id == vl.RAW_IMU:
        return mav.raw_imu_encode(int(snap.boot_s * 1e6), *acc_mg, *gyro_mrad, *mag, 0,
                                  _IMU_TEMPERATURE_CDEG)
    if msg_id in (vl.SCALED_IMU, vl.SCALED_IMU2, vl.SCALED_IMU3):
        encode = {vl.SCALED_IMU: mav.scaled_imu_encode, vl.SCALED_IMU2: mav.scaled_imu2_encode,
                  vl.SCALED_IMU3: mav.scaled_imu3_encode}[msg_id]
        return encode(boot_ms, *acc_mg, *gyro_mrad, *mag, _IMU_TEMPERATURE_CDEG)
    if msg_id == vl.SCALED_PRESSURE:
        press, temp, rho = _isa(alt)
        dynamic = 0.5 * rho * speed * speed
        return mav.scaled_pressure_encode(boot_ms, press / 100.0, dynamic / 100.0,
                                          round((temp - 273.15) * 100))
    if msg_id == vl.SIM_STATE:
        q = euler_to_quaternion(*att)
        return mav.sim_state_encode(*q, *att, *f, *rates, lat * 1e7, lon * 1e7, alt, 0.0, 0.0,
                                    *vel, lat_e7, lon_e7)
    if msg_id == vl.SIMSTATE:
        return mav.simstate_encode(*att, *f, *rates, lat_e7, lon_e7)
    if msg_id == vl.AHRS2:
        return mav.ahrs2_encode(*att, alt, lat_e7, lon_e7)
    if msg_id == vl.HIL_STATE_QUATERNION:
        acc_ned = body_to_ned(att, f)
        kinematic = (acc_ned[0], acc_ned[1], acc_ned[2] + G0_M_S2)
        return mav.hil_state_quaternion_encode(
            int(snap.boot_s * 1e6), list(euler_to_quaternion(*att)), *rates, lat_e7, lon_e7,
            round(alt * 1000), *(_i16(v * 100) for v in vel), 0, 0,
            *(_i16(a) for a in kinematic))
    if msg_id == vl.EXTENDED_SYS_STATE:
        landed = MAV_LANDED_STATE_ON_GROUND if snap.on_ground else MAV_LANDED_STATE_IN_AIR
        return mav.extended_sys_state_encode(MAV_VTOL_STATE_UNDEFINED, landed)
    if msg_id == vl.SYSTEM_TIME:
        return mav.system_time_encode(int(snap.unix_s * 1e6), boot_ms)
    if msg_id == vl.SYS_STATUS:
        # gyro, accel, mag, baro, GPS and AHRS: present, enabled, healthy.
        sensors = 0x01 | 0x02 | 0x04 | 0x08 | 0x20 | 0x200000
        return mav.sys_status_encode(sensors, sensors, sensors, 200, 12600, -1, -1,
                                     0, 0, 0, 0, 0, 0)
    if msg_id == vl.VFR_HUD:
        throttle = 0 if snap.on_ground and speed < 0.1 else 60
        return mav.vfr_hud_encode(speed, speed, round(math.degrees(att[2])) % 360, throttle,
                                  alt, -vel[2])
    raise ValueError(f"message {vl.message_name(msg_id)} is not one feed-sim --like sends")


class Link(Protocol):
    """What :class:`MotionSender` needs of a connection it is given."""

    def write(self, data: bytes) -> bool | None: ...

    def recv(self, n: int) -> bytes: ...

    def close(self) -> None: ...


class TcpServerLink:
    """``tcpin:HOST:PORT`` as ArduPilot's SITL serves it (TCP 5760): one ground station
    at a time, the next one accepted once it has gone; others wait in the backlog.

    Non-blocking throughout. A write is all or nothing: when the peer stops reading
    and the kernel's buffer fills, the rest of a half-sent packet is kept and sent
    first, and new packets are refused (``write`` returns False) until it has gone,
    as an autopilot skips messages that do not fit its link. ``drop()`` closes the
    connection and the listening socket (a vehicle rebooting: connecting is refused),
    ``listen()`` opens the port again.

    pymavlink's own ``tcpin`` does not notice a peer that closed (it keeps reading
    nothing) and so never accepts another; hence this class.
    """

    def __init__(self, host: str, port: int) -> None:
        self.host = host
        self.port = port
        self.connections = 0  # ground stations accepted so far
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self._pending = b""
        self.listen()

    @property
    def connected(self) -> bool:
        return self._client is not None

    @property
    def listening(self) -> bool:
        return self._listener is not None

    def listen(self) -> None:
        if self._listener is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            # After a reboot the same port again, also when the first was an ephemeral one.
            sock.bind((self.host, self.port))
            sock.listen(1)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._listener = sock
        self.port = int(sock.getsockname()[1])

    def _accept(self) -> None:
        if self._client is not None or self._listener is None:
            return
        try:
            client, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = client
        self._pending = b""
        self.connections += 1

    def _close_client(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
            self._pending = b""

    def recv(self, n: int = 4096) -> bytes:
        self._accept()
        if self._client is None:
            return b""
        try:
            data = self._client.recv(n)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._close_client()
            return b""
        if not data:  # the ground station closed: the next one may come
            self._close_client()
        return data

    def _flush(self) -> bool:
        """Send what is pending; True when nothing is left."""
        if self._client is None:
            return False
        while self._pending:
            try:
                sent = self._client.send(self._pending)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:  # EPIPE, ECONNRESET: the ground station has gone
                self._close_client()
                return False
            self._pending = self._pending[sent:]
        return True

    def write(self, data: bytes) -> bool:
        self._accept()
        if not self._flush():
            return False
        self._pending = bytes(data)
        self._flush()
        return True

    def drop(self) -> None:
        """Close the connection and stop listening (until :meth:`listen`)."""
        self._close_client()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def close(self) -> None:
        self.drop()
