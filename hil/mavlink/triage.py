"""Which of a poll's waiting datagrams are worth decoding: the newest, and heartbeats.

Decoding a datagram (CRC, signature, fields) costs tens of microseconds; reading one
off the socket costs a few. A sender faster than the tick (a flood) leaves hundreds
waiting per poll, and decoding them all would spend the control loop's time on
samples that the newest one supersedes anyway. So a poll reads everything, keeps
the newest ``keep`` datagrams, and of the older ones only those that carry a
HEARTBEAT (the vehicle's lock and identity); the rest are counted as superseded,
never decoded and never used. Datagram transports only: on a byte stream (TCP,
serial) a skipped chunk would break the framing, so there everything is decoded.

Pure: no socket, no clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

_V2, _V1 = 0xFD, 0xFE
_HEARTBEAT = 0
_SIGNED = 0x01


def carries_heartbeat(buf: bytes) -> bool:
    """Whether a datagram holds a HEARTBEAT, read from the packet headers alone.

    Walks the packets by their length fields; junk ends the walk (no heartbeat
    known), so a malformed datagram is never kept for this reason alone.
    """
    i, n = 0, len(buf)
    while i + 6 <= n:
        if buf[i] == _V2 and i + 10 <= n:
            if buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16 == _HEARTBEAT:
                return True
            i += 12 + buf[i + 1] + (13 if buf[i + 2] & _SIGNED else 0)
        elif buf[i] == _V1:
            if buf[i + 5] == _HEARTBEAT:
                return True
            i += 8 + buf[i + 1]
        else:
            return False
    return False


class Newest:
    """The datagrams of one poll, triaged as they are read."""

    def __init__(self, keep: int) -> None:
        if keep < 1:
            raise ValueError(f"keep {keep!r}: must be >= 1")
        self._newest: deque[bytes] = deque(maxlen=keep)
        self._beats: list[bytes] = []
        self.superseded = 0

    def add(self, datagram: bytes) -> None:
        if len(self._newest) == self._newest.maxlen:
            oldest = self._newest[0]
            if carries_heartbeat(oldest):
                self._beats.append(oldest)
            else:
                self.superseded += 1
        self._newest.append(datagram)

    def __iter__(self) -> Iterator[bytes]:
        """Kept heartbeats first (the lock before the motion), then the newest in order."""
        yield from self._beats
        yield from self._newest
