"""The MAVLink motion feed: one vehicle's validated motion, newest first.

``MavlinkFeed.poll()`` is non-blocking: it reads every datagram waiting (up to
``max_reads_per_poll``), decodes the locked vehicle's newest and, of the rest, the
newest up to a cap (:mod:`hil.mavlink.triage`; the others are superseded, counted,
never used), drops and counts what is not acceptable, and returns
the newest :class:`VehicleSample` if anything new and valid arrived, else None.
It also sends the bridge's own HEARTBEAT every ``heartbeat_period_s`` and
keeps the feed's health (``ok``, ``lost``, loss and recovery counts).

The clock is injected (seconds, monotonic); nothing here sleeps.
"""

from __future__ import annotations

import ipaddress
import os

# MAVLink 2 from the first packet: pymavlink reads this when it is imported.
os.environ["MAVLINK20"] = "1"

import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.errors import InputError
from hil.mavlink.config import MavlinkConfig
from hil.mavlink.frames import (
    DROP_REASONS,
    MOTION_MESSAGES,
    Drop,
    Reading,
    Vec3,
    VehicleSample,
    check_specific_force,
    decode,
    gravity_specific_force,
    specific_force_from_velocity,
)
from hil.mavlink.signing import SignatureChecker, wall_ticks
from hil.mavlink.triage import Newest

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4

# Force sources in order of preference: measured before simulated before derived.
FORCE_PRIORITY = ("HIGHRES_IMU", "SCALED_IMU", "SIM_STATE", "LOCAL_POSITION_NED")

_NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")
# Velocity differences over shorter or longer gaps are noise or stale.
_DERIVE_MIN_DT_S = 0.005
_DERIVE_MAX_DT_S = 0.5
_NOT_A_VEHICLE = frozenset({6, 26, 27, MAV_TYPE_ONBOARD_CONTROLLER})  # GCS, gimbal, ADSB


def parse_connection(connection: str) -> tuple[str, int | None]:
    """Validate a pymavlink connection string; return (device, baud or None).

    Network forms: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send),
    ``udp:``, ``udpbcast:``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``. Serial:
    ``/dev/ttyUSB0`` or ``COM3``, optionally ``,BAUD`` (default 115200).
    """
    c = connection.strip()
    if c.startswith(_NETWORK_PREFIXES):
        rest = c.split(":", 1)[1]
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise InputError(f"MAVLink connection {connection!r}: expected PREFIX:HOST:PORT")
        # A dotted number that is no address: pymavlink would take it and then drop
        # every send silently (its send errors are swallowed).
        if all(ch.isdigit() or ch == "." for ch in host):
            try:
                ipaddress.IPv4Address(host)
            except ValueError:
                raise InputError(f"MAVLink connection {connection!r}: {host!r} is not an IPv4 "
                                 "address (four numbers 0-255, such as 127.0.0.1)") from None
        return c, None
    if c.startswith("/dev/") or c.upper().startswith("COM"):
        device, _, baud = c.partition(",")
        if baud and (not baud.isdigit() or int(baud) <= 0):
            raise InputError(f"MAVLink connection {connection!r}: baud must be a positive integer")
        return device, int(baud) if baud else None
    raise InputError(
        f"MAVLink connection {connection!r}: use udpin:HOST:PORT, udpout:HOST:PORT, "
        "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device such as /dev/ttyUSB0,921600"
    )


def parse_source(text: str) -> tuple[int, int | None]:
    """``SYSID`` or ``SYSID:COMPID`` (1–255 each) as given to ``--source``."""
    sys_text, sep, comp_text = text.strip().partition(":")
    try:
        sysid = int(sys_text)
        compid = int(comp_text) if sep else None
    except ValueError:
        raise InputError(f"--source {text!r}: expected SYSID or SYSID:COMPID") from None
    if not 1 <= sysid <= 255 or (compid is not None and not 1 <= compid <= 255):
        raise InputError(f"--source {text!r}: ids must be in 1..255")
    return sysid, compid


def probably_vehicle(msg: Any) -> bool:
    """A HEARTBEAT from a vehicle's autopilot, not a GCS, gimbal or companion."""
    return int(msg.autopilot) != MAV_AUTOPILOT_INVALID and int(msg.type) not in _NOT_A_VEHICLE


class MavlinkFeed:
    def __init__(
        self,
        connection: str,
        config: MavlinkConfig,
        *,
        source: tuple[int, int | None] | None = None,
        signing_key: bytes | None = None,
        clock: Callable[[], float],
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        device, baud = parse_connection(connection)
        if source is not None:
            parse_source(f"{source[0]}" + (f":{source[1]}" if source[1] is not None else ""))
        self.connection = connection
        self.config = config
        self._clock = clock
        self._wall_clock = wall_clock
        self._checker = SignatureChecker(signing_key, wall_clock) if signing_key else None
        self._want = source
        self.source: tuple[int, int] | None = (
            (source[0], source[1]) if source is not None and source[1] is not None else None
        )
        self._own = (config.system_id, config.component_id)
        kwargs: dict[str, Any] = {
            "source_system": config.system_id,
            "source_component": config.component_id,
        }
        if baud is not None:
            kwargs["baud"] = baud
        try:
            self._conn: Any = mavutil.mavlink_connection(device, **kwargs)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot open MAVLink connection {connection!r}: {exc}") from None
        self._datagrams = isinstance(self._conn, mavutil.mavudp | mavutil.mavmcast)
        self._parser = mavlink2.MAVLink(None, config.system_id, config.component_id)
        self._parser.robust_parsing = True
        self._encoder = mavlink2.MAVLink(self._conn, config.system_id, config.component_id)
        if signing_key:
            self._encoder.signing.secret_key = bytes(signing_key)
            self._encoder.signing.sign_outgoing = True
        self._closed = False

        self.drops: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.accepted: dict[str, int] = {}
        self.ignored = 0
        self.superseded = 0  # older datagrams of a poll, never decoded (hil.mavlink.triage)
        self.io_errors = 0
        self.heartbeats_sent = 0
        self.loss_events = 0
        self.recoveries = 0
        self.events: list[tuple[float, str]] = []
        self.ok = False
        self._ever_ok = False
        self._last_heartbeat_s: float | None = None
        self._last_valid_s: float | None = None
        self._last_vehicle_time: dict[str, float] = {}
        self._attitude: tuple[float, Vec3, Vec3] | None = None  # (received, att, rates)
        self._forces: dict[str, tuple[float, Vec3]] = {}
        self._velocity: tuple[float, Vec3] | None = None  # (vehicle time, NED velocity)
        self._velocity_ned: Vec3 | None = None
        self._fresh = False
        self.force_source: str | None = None

    # --- lifecycle -----------------------------------------------------------

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._conn.close()

    def __enter__(self) -> MavlinkFeed:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a UDP connection (tests bind port 0)."""
        port = getattr(self._conn, "port", None)
        if self._datagrams and port is not None:
            host, number = port.getsockname()[:2]
            return str(host), int(number)
        return None

    @property
    def lost(self) -> bool:
        """The feed was ok once and has had no valid sample for ``loss_timeout_s``."""
        return self._ever_ok and not self.ok

    @property
    def signing(self) -> bool:
        return self._checker is not None

    # --- the poll --------------------------------------------------------------

    def poll(self) -> VehicleSample | None:
        """Read all waiting input; the newest valid sample, or None if nothing new."""
        if self._closed:
            raise InputError("MAVLink feed is closed")
        now = self._clock()
        self._fresh = False
        batch = Newest(self.config.max_decode_per_kind, self.config.max_decode_per_poll,
                       self.source) if self._datagrams else None
        for _ in range(self.config.max_reads_per_poll):
            try:
                data = self._conn.recv(4096)
            except OSError:
                self.io_errors += 1
                break
            if not data:
                break
            if batch is not None:
                batch.add(bytes(data))
            else:
                self._parse(data, now)
        if batch is not None:
            for data in batch:
                self._parse(data, now)
            # After the walk: the cap on decodes counts what it leaves out as it goes.
            self.superseded += batch.superseded
        self._update_health(now)
        self._heartbeat(now)
        if self._fresh and self.ok:
            return self._sample(now)
        return None

    def _parse(self, data: bytes, now: float) -> None:
        for msg in self._parser.parse_buffer(bytearray(data)) or ():
            self._handle(msg, now)
        if self._datagrams and self._parser.buf_len() > 0:
            # A datagram holds whole packets; a tail is junk, and left in
            # the parser it would eat the start of the next good datagram.
            self._count("garbage")
            self._parser.buf = bytearray()
            self._parser.buf_index = 0
            self._parser.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _count(self, reason: str) -> None:
        self.drops[reason] = self.drops.get(reason, 0) + 1

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._count("crc" if "CRC" in str(msg.reason) else "garbage")
            return
        if self._checker is not None:
            reason = self._checker.check(bytes(msg.get_msgbuf()))
            if reason is not None:
                self._count(reason)
                return
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if src == self._own or kind.startswith("UNKNOWN"):
            self.ignored += 1
            return
        if kind == "HEARTBEAT":
            self._maybe_lock(msg, src, now)
            return
        if kind not in MOTION_MESSAGES:
            self.ignored += 1
            return
        if self.source is None:
            self._count("before_lock")
            return
        if src != self.source:
            self._count("other_source")
            return
        decoded = decode(msg)
        if isinstance(decoded, Drop):
            self._count(decoded.reason)
            return
        if decoded is None:  # pragma: no cover - MOTION_MESSAGES all decode
            return
        if decoded.vehicle_time_s is not None:
            last = self._last_vehicle_time.get(kind)
            if last is not None and decoded.vehicle_time_s < last:
                self._count("time_backwards")
                return
        if not self._store(decoded, now):
            return
        if decoded.vehicle_time_s is not None:
            self._last_vehicle_time[kind] = decoded.vehicle_time_s
        self.accepted[kind] = self.accepted.get(kind, 0) + 1

    def _maybe_lock(self, msg: Any, src: tuple[int, int], now: float) -> None:
        if self.source is not None or not probably_vehicle(msg):
            return
        if self._want is not None and src[0] != self._want[0]:
            return
        self.source = src
        self.events.append((now, f"locked {src[0]}:{src[1]}"))

    def _store(self, r: Reading, now: float) -> bool:
        if r.attitude_rad is not None and r.rates_rad_s is not None:
            self._attitude = (now, r.attitude_rad, r.rates_rad_s)
            self._last_valid_s = now
            self._fresh = True
        if r.specific_force_m_s2 is not None:
            self._forces[r.message] = (now, r.specific_force_m_s2)
        if r.velocity_ned_m_s is not None:
            self._velocity_ned = r.velocity_ned_m_s
        if r.message == "LOCAL_POSITION_NED" and r.velocity_ned_m_s is not None:
            return self._derive_force(r, now)
        return True

    def _derive_force(self, r: Reading, now: float) -> bool:
        assert r.velocity_ned_m_s is not None and r.vehicle_time_s is not None
        prev, self._velocity = self._velocity, (r.vehicle_time_s, r.velocity_ned_m_s)
        if prev is None or self._attitude is None:
            return True
        dt = r.vehicle_time_s - prev[0]
        if not _DERIVE_MIN_DT_S <= dt <= _DERIVE_MAX_DT_S:
            return True
        f = specific_force_from_velocity(self._attitude[1], prev[1], r.velocity_ned_m_s, dt)
        drop = check_specific_force(f)
        if drop is not None:
            self._count(drop.reason)
            return False
        self._forces["LOCAL_POSITION_NED"] = (now, f)
        return True

    def _sample(self, now: float) -> VehicleSample:
        assert self._attitude is not None
        received, att, rates = self._attitude
        horizon = self.config.loss_timeout_s
        force: Vec3 | None = None
        self.force_source = "gravity"
        for name in FORCE_PRIORITY:
            entry = self._forces.get(name)
            if entry is not None and now - entry[0] <= horizon:
                force, self.force_source = entry[1], name
                break
        if force is None:
            force = gravity_specific_force(att)
        return VehicleSample(received, att, rates, force, self.force_source, self._velocity_ned)

    def _update_health(self, now: float) -> None:
        was = self.ok
        last = self._last_valid_s
        self.ok = last is not None and now - last <= self.config.loss_timeout_s
        if was and not self.ok:
            self.loss_events += 1
            self.events.append((now, "lost"))
            # A sender that restarted counts time from zero again; after a
            # loss its timestamps are a new series.
            self._last_vehicle_time.clear()
            self._velocity = None
        elif self.ok and not was:
            if self._ever_ok:
                self.recoveries += 1
                self.events.append((now, "recovered"))
            else:
                self.events.append((now, "started"))
            self._ever_ok = True

    def _heartbeat(self, now: float) -> None:
        period = self.config.heartbeat_period_s
        last = self._last_heartbeat_s
        if last is not None and now - last < period:
            return
        # Keep a steady 1 Hz cadence unless we fell behind by more than a period.
        self._last_heartbeat_s = now if last is None or now - last >= 2 * period else last + period
        if self._encoder.signing.sign_outgoing:
            self._encoder.signing.timestamp = max(
                self._encoder.signing.timestamp, wall_ticks(self._wall_clock())
            )
        status = MAV_STATE_ACTIVE if self.ok else MAV_STATE_STANDBY
        try:
            self._encoder.heartbeat_send(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, status
            )
        except OSError:
            self.io_errors += 1
            return
        self.heartbeats_sent += 1

    def summary(self) -> dict[str, Any]:
        """JSON-ready counters for summary.json."""
        return {
            "connection": self.connection,
            "source": list(self.source) if self.source is not None else None,
            "signing": self.signing,
            "drops": dict(self.drops),
            "drops_total": sum(self.drops.values()),
            "accepted": dict(self.accepted),
            "ignored": self.ignored,
            "superseded": self.superseded,
            "io_errors": self.io_errors,
            "heartbeats_sent": self.heartbeats_sent,
            "loss_events": self.loss_events,
            "recoveries": self.recoveries,
            "force_source": self.force_source,
            "events": [{"t_s": round(t, 6), "event": e} for t, e in self.events],
        }
