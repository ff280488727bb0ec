"""Publishing a scripted flight as a vehicle would, on absolute deadlines.

:func:`publish` is the loop behind ``stewart-hil feed-sim``: sample ``k`` is the flight at ``k / rate``,
sent at ``start + k / rate`` on the injected monotonic clock, so the stream
does not drift however long each tick's work takes. Per sample it sends
ATTITUDE (or ATTITUDE_QUATERNION) and HIGHRES_IMU; on their own cadences a
HEARTBEAT (1 Hz, first, so the receiver can lock before any motion arrives)
and LOCAL_POSITION_NED (``position_rate_hz``). Timestamps are the flight's
time, so every message's series is monotonic.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.mavlink.flights import Flight

HEARTBEAT_PERIOD_S = 1.0
POSITION_RATE_HZ = 10.0
# Further behind than this (the process was stopped or starved), the missed
# deadlines are skipped instead of sent in a burst, and counted.
MAX_BEHIND_S = 1.0
_EPS_S = 1e-9
_SLICE_S = 0.1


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
        names = [f"{name} {t:.1f} s" for t, name in self.phases[:limit]]
        more = len(self.phases) - limit
        return ", ".join(names) + (f", … ({len(self.phases)} phases in all)" if more > 0 else "")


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
