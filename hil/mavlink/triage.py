"""Which of a poll's waiting datagrams are worth decoding.

Decoding a datagram (CRC, signature, fields) costs tens of microseconds; reading one
off the socket costs a few. A sender faster than the tick (a flood) leaves hundreds
waiting per poll, and decoding them all would spend the control loop's time on
samples that newer ones supersede. So a poll reads everything and sorts each
datagram by what its packet headers say (sender and message ids, read without
decoding), then decodes:

* every datagram from the locked source, up to ``keep`` of the newest per kind
  (the same messages from the same sender): a flood of anything else, junk or
  another system, never pushes the vehicle's own samples out;
* of the rest, the newest, ``keep`` per kind, up to ``total`` decodes in all (so
  a flood of any kind costs a poll at most ``total`` decodes); while no source is
  locked, heartbeats first, since the lock needs one.

What is left is superseded: counted, never decoded, never used. Decoded datagrams
keep their arrival order, so per-message time checks see time run forward.
:meth:`Newest.ordered` also marks the newest datagram of each of the source's kinds
(before a lock: of each kind with a heartbeat, then of each kind of those heartbeats'
senders), at most ``MAX_NEWEST`` of them: the
ones a poll out of time still decodes, so the newest sample wins. Only
for datagram transports: on a byte stream (TCP, serial) a skipped chunk would
break the framing, so there everything is decoded.

Pure: no socket, no clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

_V2, _V1 = 0xFD, 0xFE
_HEARTBEAT = 0
_SIGNED = 0x01
_MAX_PACKETS = 16  # a datagram of ours holds two; more is read as junk
# The newest of this many kinds are decoded however late the poll: the vehicle's
# streams are a handful; a sender making up kinds under its id gets no more.
MAX_NEWEST = 8

Header = tuple[int, int, int]  # system id, component id, message id
Kind = tuple[Header, ...]
# Stands for whatever does not walk as whole packets (all of a junk datagram, or the
# tail after its packets): a kind with it is never the vehicle's, so bytes that merely
# start like the vehicle's packets cannot crowd out the real ones.
JUNK_TAIL: Header = (-1, -1, -1)


def headers(buf: bytes) -> Kind:
    """(system, component, message id) of each packet, from the headers alone, then
    JUNK_TAIL if the bytes do not end where a packet does."""
    out: list[Header] = []
    i, n = 0, len(buf)
    while i < n and len(out) < _MAX_PACKETS:
        if buf[i] == _V2 and i + 10 <= n:
            out.append((buf[i + 5], buf[i + 6], buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16))
            i += 12 + buf[i + 1] + (13 if buf[i + 2] & _SIGNED else 0)
        elif buf[i] == _V1 and i + 6 <= n:
            out.append((buf[i + 3], buf[i + 4], buf[i + 5]))
            i += 8 + buf[i + 1]
        else:
            break
    if i != n:
        out.append(JUNK_TAIL)
    return tuple(out)


def carries_heartbeat(buf: bytes) -> bool:
    """Whether a datagram holds a HEARTBEAT, read from the packet headers alone."""
    return _has_heartbeat(headers(buf))


class Newest:
    """The datagrams of one poll, sorted as they are read; iterate for those to decode."""

    def __init__(self, keep: int, total: int, source: tuple[int, int] | None = None) -> None:
        if keep < 1 or total < 1:
            raise ValueError(f"keep {keep!r}, total {total!r}: must be >= 1")
        self.keep, self.total, self.source = keep, total, source
        self._kinds: dict[Kind, deque[tuple[int, bytes]]] = {}
        self._n = 0
        self.superseded = 0

    def _ours(self, kind: Kind) -> bool:
        return self.source is not None and bool(kind) and all(
            (s, c) == self.source for s, c, _ in kind)  # (JUNK_TAIL is nobody's)

    def add(self, datagram: bytes) -> None:
        kind = headers(datagram)
        bucket = self._kinds.get(kind)
        if bucket is None:
            bucket = self._kinds[kind] = deque(maxlen=self.keep)
        if len(bucket) == bucket.maxlen:
            self.superseded += 1
        bucket.append((self._n, datagram))
        self._n += 1

    def __iter__(self) -> Iterator[bytes]:
        for datagram, _ in self.ordered():
            yield datagram

    def ordered(self) -> Iterator[tuple[bytes, bool]]:
        """The datagrams to decode in arrival order, each with whether it is the newest
        of one of the source's kinds (unlocked: of a kind with a heartbeat, then of the
        kinds of those heartbeats' senders; at most ``MAX_NEWEST``, the most recent):
        those are decoded even past a time budget."""
        ours = [item for kind, b in self._kinds.items() if self._ours(kind) for item in b]
        # Not locked yet, a heartbeat is what a lock needs: those go first among the rest.
        first = self.source is None
        rest = sorted(((first and _has_heartbeat(kind), *item) for kind, b in self._kinds.items()
                       if not self._ours(kind) for item in b), reverse=True)
        room = max(0, self.total - len(ours))
        self.superseded += max(0, len(rest) - room)
        if first:
            # Not locked: the heartbeats' newest, then the newest of every kind sent by
            # those heartbeats' senders, since the lock can come within this poll and the
            # vehicle's newest sample must not be lost to it.
            senders = {(s, c) for kind in self._kinds for s, c, m in kind
                       if (s, c, m) != JUNK_TAIL and m == _HEARTBEAT}
            beats = sorted((b[-1][0] for kind, b in self._kinds.items() if _has_heartbeat(kind)),
                           reverse=True)
            theirs = sorted((b[-1][0] for kind, b in self._kinds.items()
                             if kind and not _has_heartbeat(kind)
                             and all(h != JUNK_TAIL and (h[0], h[1]) in senders for h in kind)),
                            reverse=True)
            newest = (beats + theirs)[:MAX_NEWEST]
        else:
            newest = sorted((b[-1][0] for kind, b in self._kinds.items() if self._ours(kind)),
                            reverse=True)[:MAX_NEWEST]
        must = set(newest)
        for n, datagram in sorted(ours + [(n, d) for _, n, d in rest[:room]]):
            yield datagram, n in must


def _has_heartbeat(kind: Kind) -> bool:
    return any(h != JUNK_TAIL and h[2] == _HEARTBEAT for h in kind)
