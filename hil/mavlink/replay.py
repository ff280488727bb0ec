"""Replay a telemetry log (.tlog) through the same feed as a live link.

:class:`ReplayFeed` is a :class:`hil.mavlink.feed.MavlinkFeed` over a
:class:`TlogLink` instead of a socket: the same parser, decoders, validation,
source lock, signing check, force priority and health, so a replay drops,
locks and follows as the live run did. Only the link differs:

* time: the log's first timestamp is mapped to the first ``recv`` (the feed's
  first poll) on the clock passed in; from then on ``recv`` hands out, one
  packet per call, each record whose log time has come, in file order (a time
  that steps back is released with the record before it). So each poll sees
  the packets the live poll at the same run time saw, give or take the tick
  it fell in. On a stepped clock the replay is exactly repeatable.
* sending: nothing. The link says it reaches no one (``can_send`` False, so no
  stream request is made), discards any write (counted), and the feed's own
  HEARTBEAT is not even encoded.
* signing: the checker's wall clock is the log's time at the replay's now, so
  signature timestamps, which were fresh when recorded, are fresh again.

After the last record the link is silent: the feed goes lost after
``loss_timeout_s`` and the cue fades to neutral, as for any loss.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hil.errors import InputError
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.tlog import Record, Tlog, read_tlog

# After the cue's fade to neutral ends, the jerk-limited follower takes a moment to
# come to rest there (0.14 s in the replay of a feed-sim "turns" log, defaults, 50 Hz).
SETTLE_S = 0.5
# pymavlink's network schemes (hil.mavlink.feed.parse_connection): never a file.
NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def is_tlog_path(connection: str) -> bool:
    """Whether ``follow``'s CONNECTION names a log: ``*.tlog``, or an existing regular
    file (a serial device is no regular file). A network connection string never is."""
    c = connection.strip()
    if c.startswith(NETWORK_PREFIXES):
        return False
    return c.lower().endswith(".tlog") or Path(c).is_file()


class TlogLink:
    """A connection-like object (``recv``, ``write``, ``close``) that plays a log's packets
    when their time comes on ``clock``."""

    def __init__(self, records: Sequence[Record], clock: Callable[[], float]) -> None:
        if not records:
            raise InputError("replay: the log holds no packets")
        self._packets = [r.packet for r in records]
        self._t0_us = records[0].t_us
        # Seconds after the first record, never decreasing.
        self._release_s: list[float] = []
        top = 0.0
        for r in records:
            top = max(top, (r.t_us - self._t0_us) * 1e-6)
            self._release_s.append(top)
        self._clock = clock
        self._offset_s: float | None = None  # clock time of the log's first record
        self._next = 0
        self.discarded_writes = 0
        self.closed = False

    @property
    def can_send(self) -> bool:
        """A replay reaches no one: the feed then asks for no streams (hil.mavlink.streams)."""
        return False

    @property
    def started(self) -> bool:
        return self._offset_s is not None

    @property
    def played(self) -> int:
        return self._next

    @property
    def ended(self) -> bool:
        """Every record handed out: from now on the link is silent."""
        return self._next >= len(self._packets)

    @property
    def span_s(self) -> float:
        return self._release_s[-1]

    def log_time_s(self) -> float:
        """The log's UNIX time at the clock's now (its start until the replay starts)."""
        t0 = self._t0_us * 1e-6
        if self._offset_s is None:
            return t0
        return t0 + (self._clock() - self._offset_s)

    def recv(self, n: int = 4096) -> bytes:
        """The next record's packet if its time has come, else b"" (nothing waiting)."""
        if self.closed:
            return b""
        now = self._clock()
        if self._offset_s is None:
            self._offset_s = now
        i = self._next
        if i >= len(self._packets) or self._offset_s + self._release_s[i] > now:
            return b""
        self._next = i + 1
        return self._packets[i]

    def write(self, buf: bytes | bytearray) -> int:
        # A replay answers no one: whatever the feed would send goes nowhere.
        self.discarded_writes += 1
        return len(buf)

    def close(self) -> None:
        self.closed = True


class ReplayFeed(MavlinkFeed):
    """A :class:`MavlinkFeed` that plays a tlog file on the clock passed in."""

    def __init__(
        self,
        path: str | Path,
        config: MavlinkConfig,
        *,
        source: tuple[int, int | None] | None = None,
        signing_key: bytes | None = None,
        clock: Callable[[], float],
        log: Tlog | None = None,
    ) -> None:
        self.path = str(path)
        self.log = log if log is not None else read_tlog(path)
        self.link = TlogLink(self.log.records, clock)
        # Nobody to ask: the summary then says streams were off, not "no peer heard".
        config = dataclasses.replace(config, stream_request=False)
        super().__init__(self.path, config, source=source, signing_key=signing_key,
                         clock=clock, wall_clock=self.link.log_time_s, link=self.link)

    def __enter__(self) -> ReplayFeed:
        return self

    @property
    def ended(self) -> bool:
        return self.link.ended

    @property
    def span_s(self) -> float:
        """First to last record of the log, seconds."""
        return self.link.span_s

    def follow_for_s(self, follow_start_s: float, period_s: float) -> float:
        """How long ``follow`` follows when no ``--duration`` is given: until the log has
        played out, the feed has gone lost, the cue has faded to neutral and the
        follower has settled there (SETTLE_S), in whole ticks. The log starts at the
        first poll, which is the run's first tick (run time 0)."""
        end = self.span_s + self.config.loss_timeout_s + self.config.fade_out_s + SETTLE_S
        return max(1, math.ceil((end - follow_start_s) / period_s - 1e-9)) * period_s

    def _heartbeat(self, now: float) -> None:
        # A replay is no link: the recorded vehicle is not there to hear us.
        return

    def summary(self) -> dict[str, Any]:
        s = super().summary()
        s["replay"] = {
            "file": self.path,
            "records": len(self.log.records),
            "played": self.link.played,
            "span_s": round(self.span_s, 6),
            "ended": self.ended,
            "truncated_bytes": self.log.truncated_bytes,
            "discarded_writes": self.link.discarded_writes,
        }
        return s

