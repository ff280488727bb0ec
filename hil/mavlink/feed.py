"""The MAVLink motion feed: one vehicle's validated motion, newest first.

``MavlinkFeed.poll()`` is non-blocking: it reads every datagram waiting (up to
``max_reads_per_poll``), decodes the locked vehicle's newest and, of the rest, the
newest up to a cap (:mod:`hil.mavlink.triage`; the others are superseded, counted,
never used), drops and counts what is not acceptable, and returns
the newest :class:`VehicleSample` if anything new and valid arrived, else None.
It is bounded in time too (``poll_budget_s`` on the injected clock): past the budget
it decodes only the newest datagram of each of the vehicle's kinds (after the first
``BUDGET_FLOOR``, always decoded), and past ``DRAIN_BUDGETS`` budgets it reads no more.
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
from hil.mavlink.coords import Vec3, body_rates_between, gravity_specific_force, specific_force_from_velocity
from hil.mavlink.decode import (
    DROP_REASONS,
    MOTION_MESSAGES,
    Drop,
    Reading,
    VehicleSample,
    check_rates,
    check_specific_force,
    decode,
)
from hil.mavlink.link import TcpLink
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.signing import SignatureChecker, wall_ticks
from hil.mavlink.streams import StreamRequester
from hil.mavlink.tlog import TlogWriter
from hil.mavlink.triage import Newest

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4

# Specific-force sources in order of preference (docs/mavlink.md, "Fields used"): the
# vehicle's scaled IMUs; the simulator's truth; then the simulator's truth velocity
# differentiated before RAW_IMU, whose units only ArduPilot's scaling makes known
# (hil/mavlink/decode.py); then the estimated velocity differentiated. None fresh: gravity.
FORCE_PRIORITY = ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "SIM_STATE",
                  "HIL_STATE_QUATERNION", "RAW_IMU", "LOCAL_POSITION_NED")
# Whose gyro gives an AHRS2 attitude its rates: the IMUs, in the same order.
GYRO_PRIORITY = ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU")
# The fallback attitude, used only while no attitude with rates (ATTITUDE,
# ATTITUDE_QUATERNION, HIL_STATE_QUATERNION, SIM_STATE: newest wins) is fresh.
FALLBACK_ATTITUDE = "AHRS2"

_NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")
# Differences over shorter or longer gaps are noise or stale. Below the minimum the
# reference is kept, so a fast stream is differenced over a longer step, not never.
# HIL_STATE_QUATERNION's velocity is in whole cm/s: over 20 ms that is 0.5 m/s² of
# quantisation at most. AHRS2 has no timestamp: its gap is between arrivals, which
# the poll period quantises.
_DERIVE_MIN_DT_S = {"LOCAL_POSITION_NED": 0.005, "HIL_STATE_QUATERNION": 0.02, "AHRS2": 0.02}
_DERIVE_MAX_DT_S = 0.5
_NOT_A_VEHICLE = frozenset({6, 26, 27, MAV_TYPE_ONBOARD_CONTROLLER})  # GCS, gimbal, ADSB
# A poll reads datagrams for up to this many time budgets (poll_budget_s; 2 ms by
# default, some 500 reads here, more than the socket's default buffer holds): a flood
# the poll cannot drain in that fills the socket, and the kernel drops the rest.
DRAIN_BUDGETS = 8
# The budget leaves a poll's first BUDGET_FLOOR decodes alone: a vehicle's ordinary
# poll holds one datagram per stream, and a backlog of a few is decoded whole, about
# the budget's worth here (30 µs a decode). On a byte stream or a replay it is the
# first STREAM_FLOOR chunks read, each decoded whole: there nothing is skipped, the rest
# waits, and a budget that let less through than arrives in a tick (a tlog's records
# come one a read) would leave the feed further behind on every hiccup.
BUDGET_FLOOR = 8
STREAM_FLOOR = 16


# Bounds on what a flapping link or a flood of senders may add to the reports.
_MAX_LINK_EVENTS = 50
_MAX_HEARD_SOURCES = 16
_MAX_HEARD_KINDS = 32
_MAX_NOTES = 20


def _counts(counts: dict[str, int]) -> str:
    """``HEARTBEAT 3, SYS_STATUS 3``: most first."""
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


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
        record: TlogWriter | None = None,
        link: Any = None,
    ) -> None:
        # ``record``: every datagram or chunk read is also written to this tlog (closed
        # with the feed). ``link``: an open connection-like object (recv, write, close)
        # instead of opening ``connection``, which then only names it (hil.mavlink.replay).
        self.record = record
        device, baud = parse_connection(connection) if link is None else (connection, None)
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
        # Before the connection opens: a bad message name in the config refuses the run
        # with nothing left open.
        self.streams = StreamRequester(config)
        self._tcp: TcpLink | None = None
        if link is None and device.startswith("tcp:"):
            # pymavlink's mavtcp would block in connect (hil/mavlink/link.py).
            host, _, port = device[4:].rpartition(":")
            self._tcp = TcpLink(host, int(port), min_backoff_s=config.tcp_reconnect_min_s,
                                max_backoff_s=config.tcp_reconnect_max_s)
            link = self._tcp
        kwargs: dict[str, Any] = {
            "source_system": config.system_id,
            "source_component": config.component_id,
        }
        if baud is not None:
            kwargs["baud"] = baud
        try:
            self._conn: Any = (link if link is not None
                               else mavutil.mavlink_connection(device, **kwargs))
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot open MAVLink connection {connection!r}: {exc}") from None
        self._datagrams = isinstance(self._conn, mavutil.mavudp | mavutil.mavmcast)
        self._parser = mavlink2.MAVLink(None, config.system_id, config.component_id)
        self._parser.robust_parsing = True
        self._encoder = mavlink2.MAVLink(self._conn, config.system_id, config.component_id)
        if record is not None:
            # What we send goes in the log too (called only once it went out): our first
            # HEARTBEAT, at the first poll, marks the run's start in the log's time.
            self._encoder.set_send_callback(
                lambda m: record.sent(m.get_msgbuf(), self._wall_clock()))
        if signing_key:
            self._encoder.signing.secret_key = bytes(signing_key)
            self._encoder.signing.sign_outgoing = True
        self._closed = False
        self.reconnects = 0
        self._link_drops_seen = 0
        # Per sender (system, component), the decoded messages by type, for the silence note.
        self.heard: dict[tuple[int, int], dict[str, int]] = {}
        # ... and since the present wait for motion began (the note says what came in it)
        self._episode_heard: dict[tuple[int, int], dict[str, int]] = {}
        self.notes: list[str] = []  # silence notes, each one line (silence_note())
        self._episode_s: float | None = None  # since when the feed waits for motion
        self._episode_heartbeat_s: float | None = None  # the vehicle's first heartbeat since
        self._episode_named: set[str] = set()

        self.drops: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.accepted: dict[str, int] = {}
        self.ignored = 0
        self.superseded = 0  # older datagrams of a poll, never decoded (hil.mavlink.triage)
        self.over_budget = 0  # of those, left by the poll's time budget (poll_budget_s)
        self.budget_polls = 0  # polls that reached their time budget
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
        # (received, att, rates, message) of the newest attitude with rates
        self._attitude: tuple[float, Vec3, Vec3, str] | None = None
        # (received, att, rates differenced or None) of the newest AHRS2, and the
        # (received, att) its rates are differenced from
        self._ahrs2: tuple[float, Vec3, Vec3 | None] | None = None
        self._ahrs2_ref: tuple[float, Vec3] | None = None
        self._forces: dict[str, tuple[float, Vec3]] = {}
        self._gyros: dict[str, tuple[float, Vec3]] = {}  # per IMU: (received, rates)
        # per differentiated message: (vehicle time, NED velocity) to difference from
        self._velocities: dict[str, tuple[float, Vec3]] = {}
        self._velocity_ned: Vec3 | None = None
        self._landed: bool | None = None
        self._fresh = False
        self.force_source: str | None = None
        self.attitude_source: str | None = None
        self.rates_source: str | None = None
        self.force_sources_seen: dict[str, int] = {}  # samples per source
        self.attitude_sources_seen: dict[str, int] = {}

    # --- lifecycle -----------------------------------------------------------

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._conn.close()
            if self.record is not None:
                self.record.close()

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
        if self._episode_s is None:
            self._new_episode(now)  # the first poll: the feed waits for motion from now
        self._service_link(now)
        batch = Newest(self.config.max_decode_per_kind, self.config.max_decode_per_poll,
                       self.source) if self._datagrams else None
        # The time budget. Reading costs a few µs a datagram, decoding tens: everything
        # waiting is read (the newest is last in the socket) for up to DRAIN_BUDGETS
        # budgets, what is left waits for the next poll; past one budget nothing more is
        # decoded but the newest of each of the vehicle's kinds, a bounded few. So a
        # flood can neither take the tick nor hide the newest sample.
        clock, budget = self._clock, self.config.poll_budget_s
        deadline, drain_deadline = now + budget, now + DRAIN_BUDGETS * budget
        out_of_time = False
        for n_read in range(1, self.config.max_reads_per_poll + 1):
            try:
                data = self._conn.recv(4096)
            except OSError:
                self.io_errors += 1
                break
            if not data:
                break
            if self.record is not None:
                self.record.received(data, self._wall_clock(), datagram=self._datagrams)
            if batch is not None:
                batch.add(bytes(data))
            else:
                self._parse(data, now)  # a byte stream: a chunk skipped would break framing
            t = clock()
            if t >= drain_deadline or (batch is None and n_read >= STREAM_FLOOR and t >= deadline):
                out_of_time = True
                break
        if batch is not None:
            skipped = 0
            for i, (data, newest) in enumerate(batch.ordered()):
                if i >= BUDGET_FLOOR and (out_of_time or clock() >= deadline):
                    out_of_time = True
                    if not newest:
                        skipped += 1
                        continue
                self._parse(data, now)
            # After the walk: the cap on decodes counts what it leaves out as it goes.
            self.superseded += batch.superseded + skipped
            self.over_budget += skipped
        self.budget_polls += out_of_time
        self._watch_link(now)
        self._update_health(now)
        self._heartbeat(now)
        self._ask(now)
        self._watch_link(now)
        self._check_silence(now)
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
        self._hear(src, kind)
        if kind == "HEARTBEAT":
            self._maybe_lock(msg, src, now)
            if src == self.source:
                self._vehicle_heartbeat(now)
            return
        if src == self.source:
            self._from_vehicle(kind, msg, now)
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
        """Keep what a valid reading says; False (counted) when what it implies is absurd."""
        if r.message == "EXTENDED_SYS_STATE":
            # Not motion, and nothing to say about the motion stream's health: only
            # kept, for the samples to carry.
            self._landed = r.landed
            return True
        if r.message == FALLBACK_ATTITUDE:
            return self._store_ahrs2(r, now)
        derived: Vec3 | None = None
        if r.message in _DERIVE_MIN_DT_S and r.velocity_ned_m_s is not None:
            # Before anything is kept: a refused message leaves nothing behind.
            out = self._derive_force(r, now)
            if isinstance(out, Drop):
                self._count(out.reason)
                return False
            derived = out
        if r.attitude_rad is not None and r.rates_rad_s is not None:
            self._attitude = (now, r.attitude_rad, r.rates_rad_s, r.message)
            self._last_valid_s = now
            self._fresh = True
        elif r.rates_rad_s is not None:  # an IMU's gyro
            self._gyros[r.message] = (now, r.rates_rad_s)
        if r.specific_force_m_s2 is not None:
            self._forces[r.message] = (now, r.specific_force_m_s2)
        elif derived is not None:
            self._forces[r.message] = (now, derived)
        if r.velocity_ned_m_s is not None:
            self._velocity_ned = r.velocity_ned_m_s
        return True

    def _derive_force(self, r: Reading, now: float) -> Vec3 | Drop | None:
        """Body specific force f = Rᵀ(dv/dt − g) from this message's NED velocity and
        the reference one of the same message; None when there is no usable pair.
        The attitude is the message's own where it has one (HIL_STATE_QUATERNION).
        A refused one still becomes the reference: a real step (an estimator reset)
        then costs two messages, not the stream."""
        assert r.velocity_ned_m_s is not None and r.vehicle_time_s is not None
        ref = self._velocities.get(r.message)
        if ref is not None and r.vehicle_time_s - ref[0] < _DERIVE_MIN_DT_S[r.message]:
            return None  # too close to the reference (or the same sample again): keep it
        self._velocities[r.message] = (r.vehicle_time_s, r.velocity_ned_m_s)
        if ref is None or r.vehicle_time_s - ref[0] > _DERIVE_MAX_DT_S:
            return None
        att = r.attitude_rad
        if att is None:
            current = self._current_attitude(now)
            if current is None:
                return None
            att = current[1]
        dt = r.vehicle_time_s - ref[0]
        f = specific_force_from_velocity(att, ref[1], r.velocity_ned_m_s, dt)
        return check_specific_force(f) or f

    def _store_ahrs2(self, r: Reading, now: float) -> bool:
        """AHRS2's attitude, with rates differenced from the AHRS2 before it: over
        arrival times (it has no timestamp), through the relative rotation. They are
        used only when no IMU gyro is fresh (:meth:`_sample`)."""
        assert r.attitude_rad is not None
        att, ref = r.attitude_rad, self._ahrs2_ref
        rates = self._ahrs2[2] if self._ahrs2 is not None else None
        if ref is None or now - ref[0] > _DERIVE_MAX_DT_S:
            self._ahrs2_ref, rates = (now, att), None  # a new series: no rates yet
        elif now - ref[0] >= _DERIVE_MIN_DT_S[FALLBACK_ATTITUDE]:
            derived = body_rates_between(ref[1], att, now - ref[0])
            self._ahrs2_ref = (now, att)
            drop = check_rates(derived)
            if drop is not None:  # a jump, not a rotation; the next one differences from it
                self._count(drop.reason)
                return False
            rates = derived
        # else: arrived with the reference (one poll): keep it and the last rates
        self._ahrs2 = (now, att, rates)
        self._last_valid_s = now
        self._fresh = True
        return True

    def _current_attitude(self, now: float) -> tuple[float, Vec3, Vec3 | None, str] | None:
        """(received, attitude, rates or None, message): the newest attitude with rates
        while it is fresh, else AHRS2 if that is newer, else the stale one."""
        primary, fallback = self._attitude, self._ahrs2
        if primary is not None and (now - primary[0] <= self.config.loss_timeout_s
                                    or fallback is None or fallback[0] <= primary[0]):
            return primary
        if fallback is not None:
            return (fallback[0], fallback[1], fallback[2], FALLBACK_ATTITUDE)
        return None

    def _first_fresh(self, table: dict[str, tuple[float, Vec3]], names: tuple[str, ...],
                     now: float) -> tuple[str, Vec3] | None:
        for name in names:
            entry = table.get(name)
            if entry is not None and now - entry[0] <= self.config.loss_timeout_s:
                return name, entry[1]
        return None

    def _sample(self, now: float) -> VehicleSample:
        current = self._current_attitude(now)
        assert current is not None  # a sample follows an attitude-bearing message
        received, att, own_rates, source = current
        rates_source = source
        rates: Vec3 | None = own_rates
        if source == FALLBACK_ATTITUDE:
            # AHRS2 carries no rates: a fresh IMU's gyro measures them; the attitudes
            # differenced are the next best; with neither (the first AHRS2 of a series),
            # none: the rotational channel then sees no rotation.
            gyro = self._first_fresh(self._gyros, GYRO_PRIORITY, now)
            if gyro is not None:
                rates_source, rates = gyro
            elif own_rates is None:
                rates_source = "none"
        if rates is None:
            rates = (0.0, 0.0, 0.0)
        found = self._first_fresh(self._forces, FORCE_PRIORITY, now)
        force_source, force = found if found is not None else ("gravity", gravity_specific_force(att))
        self.force_source, self.attitude_source, self.rates_source = (
            force_source, source, rates_source)
        self.force_sources_seen[force_source] = self.force_sources_seen.get(force_source, 0) + 1
        self.attitude_sources_seen[source] = self.attitude_sources_seen.get(source, 0) + 1
        return VehicleSample(received, att, rates, force, force_source, self._velocity_ned,
                             landed=self._landed, attitude_source=source)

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
            self._velocities.clear()
        elif self.ok and not was:
            if self._ever_ok:
                self.recoveries += 1
                self.events.append((now, "recovered"))
            else:
                self.events.append((now, "started"))
            self._ever_ok = True

    def _heartbeat(self, now: float) -> None:
        if self._tcp is not None and not self._tcp.connected:
            return  # sent at once when the link is up
        period = self.config.heartbeat_period_s
        last = self._last_heartbeat_s
        if last is not None and now - last < period:
            return
        # Keep a steady 1 Hz cadence unless we fell behind by more than a period.
        self._last_heartbeat_s = now if last is None or now - last >= 2 * period else last + period
        self._sign_now()
        status = MAV_STATE_ACTIVE if self.ok else MAV_STATE_STANDBY
        # Asking for data, we are a ground station: ArduPilot and PX4 stream to a link on
        # which they see one (docs/mavlink.md, "Asking for data").
        mav_type = MAV_TYPE_GCS if self.streams.enabled else MAV_TYPE_ONBOARD_CONTROLLER
        try:
            self._encoder.heartbeat_send(mav_type, MAV_AUTOPILOT_INVALID, 0, 0, status)
        except OSError:
            self.io_errors += 1
            return
        self.heartbeats_sent += 1

    def _sign_now(self) -> None:
        if self._encoder.signing.sign_outgoing:
            self._encoder.signing.timestamp = max(
                self._encoder.signing.timestamp, wall_ticks(self._wall_clock())
            )

    # --- asking for data, the link, silence ---------------------------------------

    @property
    def can_send(self) -> bool:
        """Whether a packet sent now reaches anyone: a ``udpin`` that has heard no
        peer sends nowhere, nor a TCP link that is down."""
        conn = self._conn
        if isinstance(conn, mavutil.mavudp) and conn.udp_server:
            return bool(conn.clients)
        if isinstance(conn, mavutil.mavtcpin):
            return conn.port is not None
        return bool(getattr(conn, "can_send", True))

    @property
    def link_drops(self) -> int:
        return self._tcp.drops if self._tcp is not None else 0

    def silence_note(self) -> str | None:
        """The newest one-line note of a silent feed (no heartbeat, or heartbeats and no
        motion, for ``silent_after_s``), or None; every note is in ``notes``."""
        return self.notes[-1] if self.notes else None

    def _ask(self, now: float) -> None:
        for msg in self.streams.due(now, can_send=self.can_send):
            self._sign_now()
            try:
                self._encoder.send(msg)
            except OSError:
                self.io_errors += 1

    def _service_link(self, now: float) -> None:
        if self._tcp is None or not self._tcp.service(now):
            return
        # A new connection: a packet cut by the old one must not eat the first new one.
        self._parser.buf = bytearray()
        self._parser.buf_index = 0
        self._parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if self.record is not None:
            self.record.new_stream()  # nor, in the log, the first packet of the new one
        if self._tcp.connects > 1:
            self.reconnects += 1
            if self.reconnects <= _MAX_LINK_EVENTS:
                self.events.append((now, "link back"))
            self.streams.link_restored(now)
            self._new_episode(now)

    def _watch_link(self, now: float) -> None:
        if self._tcp is None or self._tcp.drops == self._link_drops_seen:
            return
        self._link_drops_seen = self._tcp.drops
        if self._link_drops_seen <= _MAX_LINK_EVENTS:
            self.events.append((now, f"link dropped: {self._tcp.last_error}"))
        self._new_episode(now)

    def _hear(self, src: tuple[int, int], kind: str) -> None:
        for table in (self.heard, self._episode_heard):
            kinds = table.get(src)
            if kinds is None:
                if len(table) >= _MAX_HEARD_SOURCES:
                    continue  # a flood of made-up senders must not grow this without end
                kinds = table[src] = {}
            if kind in kinds or len(kinds) < _MAX_HEARD_KINDS:
                kinds[kind] = kinds.get(kind, 0) + 1

    def _vehicle_heartbeat(self, now: float) -> None:
        assert self.source is not None
        if self._episode_heartbeat_s is None:
            self._episode_heartbeat_s = now
        reasks = len(self.streams.reasks)
        self.streams.heartbeat(self.source, now)
        if len(self.streams.reasks) > reasks:
            self._reasked(now, "HEARTBEAT")

    def _from_vehicle(self, kind: str, msg: Any, now: float) -> None:
        if kind == "COMMAND_ACK":
            self.streams.ack(msg, self._own, now)
            return
        boot_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(boot_ms, int) and self.streams.boot_time(boot_ms, now):
            self._reasked(now, kind)

    def _reasked(self, now: float, kind: str) -> None:
        # The vehicle rebooted (streams.reasks says when and how it showed): from now
        # it is waited for afresh, and named if it stays silent. The message that
        # showed it is the first of the new wait.
        assert self.source is not None
        self._new_episode(now)
        self._episode_heartbeat_s = now
        self._episode_heard = {self.source: {kind: 1}}

    def _new_episode(self, now: float) -> None:
        self._episode_s = now
        self._episode_heartbeat_s = None
        self._episode_named = set()
        self._episode_heard = {}

    def _check_silence(self, now: float) -> None:
        assert self._episode_s is not None
        if self._last_valid_s is not None and self._last_valid_s >= self._episode_s:
            return  # motion came since
        if len(self.notes) >= _MAX_NOTES:
            return
        after = self.config.silent_after_s
        first_beat = self._episode_heartbeat_s
        note = None
        if first_beat is None:
            if "no_heartbeat" not in self._episode_named and now - self._episode_s >= after:
                self._episode_named.add("no_heartbeat")
                note = self._no_heartbeat_note(now - self._episode_s)
        elif "no_motion" not in self._episode_named and now - first_beat >= after:
            self._episode_named.add("no_motion")
            note = self._no_motion_note(now - first_beat)
        if note is not None:
            self.notes.append(note)
            self.events.append((now, note.removeprefix("feed: ")))

    def _no_heartbeat_note(self, silent_s: float) -> str:
        whose = f" from system {self._want[0]}" if self._want is not None else ""
        parts = [f"feed: no vehicle heartbeat{whose} on {self.connection} for {silent_s:.1f} s"]
        if self._tcp is not None:
            parts.append(f"link {self._tcp.describe()}")
        elif not self.can_send:
            parts.append("no peer has sent a packet")
        heard = ", ".join(f"{s[0]}:{s[1]} {_counts(k)}" for s, k in self._episode_heard.items())
        parts.append(f"heard: {heard or 'nothing'}")
        return "; ".join(parts)

    def _no_motion_note(self, silent_s: float) -> str:
        assert self.source is not None
        came = self._episode_heard.get(self.source, {})
        # Its answers to our asking are no data either.
        only_beats = set(came) - {"COMMAND_ACK"} <= {"HEARTBEAT"}
        what = "sends HEARTBEAT only" if only_beats else "sends no motion"
        text = (f"feed: vehicle {self.source[0]}:{self.source[1]} {what} for {silent_s:.1f} s; "
                f"{self.streams.describe(self.can_send)}; came: {_counts(came) or 'nothing'}")
        dropped = {k: v for k, v in self.drops.items() if v}
        if dropped:
            text += f"; dropped so far: {_counts(dropped)}"
        return text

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
            "over_budget": self.over_budget,
            "budget_polls": self.budget_polls,
            "poll_budget_s": self.config.poll_budget_s,
            "io_errors": self.io_errors,
            "heartbeats_sent": self.heartbeats_sent,
            "loss_events": self.loss_events,
            "recoveries": self.recoveries,
            "force_source": self.force_source,
            "force_sources_seen": dict(self.force_sources_seen),
            "attitude_source": self.attitude_source,
            "attitude_sources_seen": dict(self.attitude_sources_seen),
            "rates_source": self.rates_source,
            "landed": self._landed,
            "streams": {**self.streams.summary(),
                        "asked": self.streams.describe(self.can_send)},
            "can_send": self.can_send,
            "link": None if self._tcp is None else {
                "state": self._tcp.state,
                "connects": self._tcp.connects,
                "attempts": self._tcp.attempts,
                "failed_attempts": self._tcp.failed_attempts,
                "last_error": self._tcp.last_error,
            },
            "link_drops": self.link_drops,
            "reconnects": self.reconnects,
            "heard": {f"{s[0]}:{s[1]}": dict(k) for s, k in self.heard.items()},
            "silence_notes": list(self.notes),
            "events": [{"t_s": round(t, 6), "event": e} for t, e in self.events],
        }
