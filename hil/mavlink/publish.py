"""Publishing a scripted flight as a vehicle would, on absolute deadlines.

:func:`publish` is the loop behind ``stewart-hil feed-sim``: sample ``k`` is the flight at ``k / rate``,
sent at ``start + k / rate`` on the injected monotonic clock, so the stream
does not drift however long each tick's work takes. Per sample it sends
ATTITUDE (or ATTITUDE_QUATERNION) and HIGHRES_IMU; on their own cadences a
HEARTBEAT (1 Hz, first, so the receiver can lock before any motion arrives)
and LOCAL_POSITION_NED (``position_rate_hz``). Timestamps are the flight's
time, so every message's series is monotonic.

:func:`publish_like` is ``feed-sim --like ardupilot|px4``: a
:class:`~hil.mavlink.vehiclelike.VehicleLike` decides what is due when and how a
request is answered; this loop reads the link, sends the answers and what is due
(each message computed from the flight at the moment it goes out), and sleeps
until the next thing is due, never longer than ``POLL_S`` so a request is answered
within a few milliseconds. Timestamps there are the autopilot's boot time, which
starts again from 0 after a reboot.
"""

from __future__ import annotations

import contextlib
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.mavlink import vehiclelike as vl
from hil.mavlink.flights import Flight
from hil.mavlink.sender import Snapshot, encode_vehicle_message

HEARTBEAT_PERIOD_S = 1.0
POSITION_RATE_HZ = 10.0
# Further behind than this (the process was stopped or starved), the missed
# deadlines are skipped instead of sent in a burst, and counted.
MAX_BEHIND_S = 1.0
_EPS_S = 1e-9
_SLICE_S = 0.1
# --like: the longest sleep between reads of the link (an answer within this).
POLL_S = 0.005


@dataclass
class PublishReport:
    """What one :func:`publish` sent."""

    profile: str
    rate_hz: float
    samples: int = 0
    heartbeats: int = 0
    positions: int = 0
    faults: int = 0
    skipped: int = 0  # deadlines skipped after falling MAX_BEHIND_S behind
    flight_s: float = 0.0  # flight time of the last sample
    phases: list[tuple[float, str]] = field(default_factory=list)  # (flight time, entered)
    stopped_by: str | None = None

    def phases_line(self, limit: int = 12) -> str:
        return _phases_line(self.phases, limit)


def _phases_line(phases: list[tuple[float, str]], limit: int) -> str:
    names = [f"{name} {t:.1f} s" for t, name in phases[:limit]]
    more = len(phases) - limit
    return ", ".join(names) + (f", … ({len(phases)} phases in all)" if more > 0 else "")


def _next(due_s: float, period_s: float, t_s: float) -> float:
    """The next due time: a steady cadence, or a fresh one after a skip."""
    due_s += period_s
    return due_s if due_s > t_s else t_s + period_s


def publish(sender: Any, flight: Flight, *, rate_hz: float, duration_s: float | None,
            faults: Sequence[str] = (), fault_rate_hz: float = 0.0, quaternion: bool = False,
            imu: bool = True, position_rate_hz: float = POSITION_RATE_HZ, seed: int = 1,
            clock: Callable[[], float] = time.monotonic,
            sleep: Callable[[float], None] = time.sleep,
            stop: Callable[[], str | None] = lambda: None) -> PublishReport:
    """Send ``flight`` through ``sender`` (a :class:`~hil.mavlink.sender.MotionSender`)
    for ``duration_s`` of flight time (None: until ``stop()`` names a reason)."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz {rate_hz!r} must be finite and > 0")
    report = PublishReport(flight.profile.name, rate_hz)
    rng = random.Random(seed)
    kinds = list(faults)
    period = 1.0 / rate_hz
    position_period = 1.0 / position_rate_hz if position_rate_hz > 0 else math.inf
    next_heartbeat = next_position = 0.0
    start = clock()
    k = 0
    while True:
        t = k * period
        if duration_s is not None and t >= duration_s - _EPS_S:
            break
        report.stopped_by = stop()
        if report.stopped_by is not None:
            break
        # In slices, so a stop (Ctrl-C) is seen within a tenth of a second at any rate.
        while (delay := start + t - clock()) > 0 and report.stopped_by is None:
            sleep(min(delay, _SLICE_S))
            report.stopped_by = stop()
        if report.stopped_by is not None:
            break
        state = flight.advance(t)
        if not report.phases or report.phases[-1][1] != flight.phase:
            report.phases.append((t, flight.phase))
        if t >= next_heartbeat - _EPS_S:
            sender.heartbeat()
            report.heartbeats += 1
            next_heartbeat = _next(next_heartbeat, HEARTBEAT_PERIOD_S, t)
        sender.send_state(t, state, quaternion=quaternion, imu=imu)
        report.samples += 1
        report.flight_s = t
        if t >= next_position - _EPS_S:
            pos = state.position_ned_m or (0.0, 0.0, 0.0)
            sender.send(sender.local_position_ned(t, pos, state.velocity_ned_m_s))
            report.positions += 1
            next_position = _next(next_position, position_period, t)
        if kinds and rng.random() < fault_rate_hz * period:
            sender.send_fault(rng.choice(kinds), t, rng)
            report.faults += 1
        sender.receive()  # keep our socket drained of the receiver's heartbeats
        k += 1
        behind = clock() - (start + k * period)
        if behind > MAX_BEHIND_S:
            resume = math.ceil((clock() - start) / period)
            report.skipped += resume - k
            k = resume
    return report


@dataclass
class LikeReport:
    """What one :func:`publish_like` did; ``vehicle`` is the VehicleLike's summary."""

    profile: str
    like: str
    flight_s: float = 0.0
    connections: int | None = None  # TCP: ground stations accepted
    dropped: int = 0  # packets the link refused (nobody connected, a stalled peer)
    phases: list[tuple[float, str]] = field(default_factory=list)
    stopped_by: str | None = None
    vehicle: dict[str, Any] = field(default_factory=dict)

    def phases_line(self, limit: int = 12) -> str:
        return _phases_line(self.phases, limit)


def publish_like(sender: Any, vehicle: vl.VehicleLike, flight: Flight, *,
                 duration_s: float | None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 wall_clock: Callable[[], float] = time.time,
                 stop: Callable[[], str | None] = lambda: None) -> LikeReport:
    """Run ``vehicle`` on ``sender`` (a :class:`~hil.mavlink.sender.MotionSender`) for
    ``duration_s`` seconds of flight (None: until ``stop()`` names a reason).

    The flight's time is the time since start; the vehicle reboots (``reboot_at_s``)
    in that time. A TCP link (``sender.conn`` with ``drop``/``listen``) is closed
    when the vehicle goes down and listens again when it is back.
    """
    report = LikeReport(flight.profile.name, vehicle.kind)
    link = sender.conn
    start = clock()
    while True:
        t = clock() - start
        if duration_s is not None and t >= duration_s - _EPS_S:
            break
        report.stopped_by = stop()
        if report.stopped_by is not None:
            break
        state = flight.advance(t)
        report.flight_s = t
        if not report.phases or report.phases[-1][1] != flight.phase:
            report.phases.append((t, flight.phase))
        on_ground = flight.phase in vl.GROUND_PHASES

        def emit(msg_id: int, state: Any = state, t: float = t, on_ground: bool = on_ground) -> None:
            snap = Snapshot(vehicle.kind, vehicle.boot_time_s(t), state, on_ground, wall_clock())
            if sender.send(encode_vehicle_message(sender.mav, msg_id, snap)):
                vehicle.note_sent(msg_id)

        # Requests first: an answer and the stream it starts go out on this pass.
        for msg in sender.receive():
            for reply in vehicle.handle(msg, t):
                if isinstance(reply, vl.Ack):
                    sender.send(sender.mav.command_ack_encode(
                        reply.command, reply.result, 0, 0, reply.target_system,
                        reply.target_component))
                elif isinstance(reply, vl.Interval):
                    sender.send(sender.mav.message_interval_encode(reply.msg_id,
                                                                   reply.interval_us))
                else:
                    emit(reply.msg_id)
        step = vehicle.step(t)
        if step.went_down and hasattr(link, "drop"):
            link.drop()  # ArduPilot's TCP port: the connection closes, connecting is refused
        if vehicle.up(t) and not getattr(link, "listening", True):
            # A port taken for now is tried again on the next pass.
            with contextlib.suppress(OSError):
                link.listen()
        for msg_id in step.due:
            emit(msg_id)
        now = clock() - start
        wait = vehicle.next_event_s(now) - now
        if duration_s is not None:
            wait = min(wait, duration_s - now)
        if wait > 0:
            sleep(min(wait, POLL_S))
    report.connections = getattr(link, "connections", None)
    report.dropped = sender.dropped
    report.vehicle = vehicle.summary()
    return report
