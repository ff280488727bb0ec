"""Telemetry logs (.tlog): each MAVLink packet after its 64-bit big-endian µs UNIX time.

The format Mission Planner and QGroundControl save and pymavlink reads
(``mavutil.mavlink_connection("file.tlog")``): no file header, no length field,
record after record of ``>Q`` microseconds since 1970 followed by one raw
MAVLink 1 or 2 packet. A packet's length is read from its own header, so a
record is found by framing the packet, never by decoding it; the CRC and the
fields are left to whoever replays it (the feed counts a bad packet in the log
as it counted it live).

Pure: bytes and streams in and out, no socket, no clock. The writer is handed
each datagram or chunk with the wall time it was read at, and each packet the
bridge sent with the time it went out (a ground station's tlog holds its own
packets too). The bridge sends its first HEARTBEAT at its first poll, so a log
it recorded starts at the run's start even when the vehicle came later: that
is what lets a replay line the log up with the run (hil.mavlink.replay).

What is written, per packet as a tlog is:

* every packet that frames (a start byte, a header, the length it gives),
  whether its CRC or signature is good or not: a replay then drops what the
  live feed dropped, for the same reason;
* not bytes that frame as no packet (a stray byte, a truncated packet at the
  end of a datagram): a tlog has no length field, so junk in it would throw
  every reader off the next records. They are counted (``skipped_bytes``).

A datagram holds whole packets: its tail is dropped at its end, as the live
parser drops it. A byte stream (TCP, serial) keeps an incomplete packet until
the chunk that completes it arrives, and stamps it with that chunk's time.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from hil.errors import InputError

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_SIGNED = 0x01
_SIGNATURE_LEN = 13
_STAMP = struct.Struct(">Q")
STAMP_LEN = _STAMP.size
# Plausible UNIX times, 2000-01-01 to 2100-01-01 in µs: random bytes (or a log of
# boot times) fail this on the first record, a real tlog never does.
MIN_TIME_US = 946_684_800_000_000
MAX_TIME_US = 4_102_444_800_000_000
# pymavlink's own tlog writer clears the low two bits (MAVProxy keeps a link number
# there, and pymavlink reads it back as one): written the same, every record of ours
# reads as link 0.
_LINK_BITS = 3
FORMAT = ("a tlog is each MAVLink packet after its 64-bit big-endian µs UNIX time, "
          "as Mission Planner and QGroundControl save them")


def packet_length(buf: bytes | bytearray | memoryview, i: int = 0) -> int | None:
    """Length of the packet whose start byte is ``buf[i]``: its header says so.

    None if ``buf[i]`` is no start byte or the header is not all there yet (a
    MAVLink 2 packet needs three bytes for its length and signed flag). The
    length may run past the end of ``buf`` (the packet is incomplete).
    """
    n = len(buf)
    if i >= n:
        return None
    magic = buf[i]
    if magic == MAGIC_V2:
        if i + 3 > n:
            return None
        return 12 + buf[i + 1] + (_SIGNATURE_LEN if buf[i + 2] & _SIGNED else 0)
    if magic == MAGIC_V1:
        if i + 2 > n:
            return None
        return 8 + buf[i + 1]
    return None


def split_packets(buf: bytes | bytearray) -> tuple[list[bytes], int, bytes]:
    """Frame ``buf`` into packets: (whole packets, bytes skipped, incomplete tail).

    Bytes before a start byte are skipped one by one, as pymavlink's parser does
    ("bad prefix"). A framed packet is taken whole, good CRC or not (pymavlink
    also steps over a bad packet's whole length). The tail is what may still
    become a packet: a start byte and less than the packet its header promises.
    """
    spans, skipped, end = _frame(buf)
    return [bytes(buf[a:b]) for a, b in spans], skipped, bytes(buf[end:])


def _frame(buf: bytes | bytearray) -> tuple[list[tuple[int, int]], int, int]:
    """(start, end) of each whole packet, bytes skipped, where the incomplete tail starts.

    On the control loop's path for every datagram recorded, hence inlined.
    """
    spans: list[tuple[int, int]] = []
    skipped = 0
    i, n = 0, len(buf)
    while i < n:
        magic = buf[i]
        if magic == MAGIC_V2:
            if i + 3 > n:
                break
            j = i + 12 + buf[i + 1] + (_SIGNATURE_LEN if buf[i + 2] & _SIGNED else 0)
        elif magic == MAGIC_V1:
            if i + 2 > n:
                break
            j = i + 8 + buf[i + 1]
        else:
            skipped += 1
            i += 1
            continue
        if j > n:
            break
        spans.append((i, j))
        i = j
    return spans, skipped, i


@dataclass(frozen=True)
class Record:
    t_us: int  # µs since 1970, as written
    packet: bytes  # one raw MAVLink packet

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6


def stamp_us(wall_s: float) -> int:
    """A wall time (s since 1970) as a record's timestamp, as pymavlink writes it."""
    return int(wall_s * 1e6) & ~_LINK_BITS


def encode_record(t_us: int, packet: bytes) -> bytes:
    if not 0 <= t_us < 1 << 64:
        raise ValueError(f"timestamp {t_us!r} µs does not fit 64 bits")
    return _STAMP.pack(t_us) + packet


def encode(records: Iterable[Record]) -> bytes:
    return b"".join(encode_record(r.t_us, r.packet) for r in records)


@dataclass(frozen=True)
class Tlog:
    records: tuple[Record, ...]
    truncated_bytes: int = 0  # an incomplete last record (a log cut off mid-write), ignored

    @property
    def start_us(self) -> int:
        return self.records[0].t_us

    @property
    def span_s(self) -> float:
        """First to last record; 0 for one record. Times that step back count as no time."""
        last = max(r.t_us for r in self.records)
        return (last - self.start_us) * 1e-6


def decode(data: bytes, name: str = "tlog") -> Tlog:
    """Every record of a tlog's bytes; InputError if they are no tlog or hold no record.

    Strict: each record must have a plausible timestamp and a packet that frames,
    since one wrong length would make every later record garbage. Only the last
    record may be cut short (a log whose writer was killed): it is left out and
    counted.
    """
    if not data:
        raise InputError(f"{name}: empty file, no MAVLink packets to replay")
    records: list[Record] = []
    i, n = 0, len(data)
    while i < n:
        if i + STAMP_LEN > n:
            if not records:
                raise InputError(f"{name}: not a tlog ({n} bytes, shorter than one record); "
                                 f"{FORMAT}")
            return Tlog(tuple(records), n - i)
        (t_us,) = _STAMP.unpack_from(data, i)
        where = f"record {len(records) + 1} at byte {i}"
        if not MIN_TIME_US <= t_us < MAX_TIME_US:
            raise InputError(f"{name}: not a tlog ({where}: time {t_us} µs is no UNIX time "
                             f"in 2000-2100); {FORMAT}")
        j = i + STAMP_LEN
        if j < n and data[j] not in (MAGIC_V1, MAGIC_V2):
            raise InputError(f"{name}: not a tlog ({where}: byte 0x{data[j]:02X} starts "
                             f"no MAVLink packet, expected 0xFD or 0xFE); {FORMAT}")
        length = packet_length(data, j)
        if length is None or j + length > n:
            if not records:
                raise InputError(f"{name}: not a tlog ({where}: the packet is cut off at the "
                                 f"end of the file); {FORMAT}")
            return Tlog(tuple(records), n - i)
        records.append(Record(t_us, bytes(data[j:j + length])))
        i = j + length
    return Tlog(tuple(records))


def read_tlog(path: str | Path) -> Tlog:
    """A tlog file's records; a missing, unreadable, empty or foreign file → InputError."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"replay {str(p)!r}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"replay {str(p)!r}: a directory, not a tlog file") from None
    except OSError as exc:
        raise InputError(f"replay {str(p)!r}: cannot read: {exc.strerror or exc}") from None
    return decode(data, f"replay {str(p)!r}")


class TlogWriter:
    """Records what a link received, per packet with the wall time it was read at.

    ``received`` is called from the control loop, so it never raises: a write that
    fails (disk full) stops the recording, says why in ``error``, and the run goes on.
    The stream is flushed at most every ``flush_every_s`` of wall time and at close.
    """

    def __init__(self, stream: BinaryIO, *, name: str = "tlog",
                 flush_every_s: float = 1.0) -> None:
        if not flush_every_s > 0:
            raise ValueError(f"flush_every_s {flush_every_s!r}: must be > 0")
        self.name = name
        self._stream = stream
        self._flush_every_s = flush_every_s
        self._last_flush_s: float | None = None
        self._pending = b""  # a byte stream's incomplete packet
        self.packets = 0  # written, both ways
        self.sent_packets = 0  # of those, the bridge's own
        self.bytes = 0  # written, timestamps included
        self.skipped_bytes = 0
        self.error: str | None = None
        self._closed = False

    def received(self, data: bytes | bytearray, wall_s: float, *, datagram: bool) -> None:
        """One datagram (whole packets) or one chunk of a byte stream, read at ``wall_s``."""
        if self._closed or self.error is not None:
            return
        buf = data if datagram else self._pending + data
        spans, skipped, end = _frame(buf)
        self.skipped_bytes += skipped
        if datagram:
            self.skipped_bytes += len(buf) - end  # the live parser drops it at its end
        else:
            self._pending = bytes(buf[end:])
        if spans:
            stamp = _STAMP.pack(stamp_us(wall_s))
            if len(spans) == 1:
                a, b = spans[0]
                chunk = stamp + buf[a:b]
            else:
                chunk = b"".join(stamp + buf[a:b] for a, b in spans)
            if self._write(bytes(chunk)):
                self.packets += len(spans)
        if self._last_flush_s is None:
            self._last_flush_s = wall_s
        elif wall_s - self._last_flush_s >= self._flush_every_s:
            self._last_flush_s = wall_s
            self._flush()

    def new_stream(self) -> None:
        """A byte stream reconnected: a packet the old connection cut is not completed by
        the new one's bytes (as the feed resets its parser). Its start is counted skipped."""
        self.skipped_bytes += len(self._pending)
        self._pending = b""

    def sent(self, packet: bytes | bytearray, wall_s: float) -> None:
        """One whole packet the bridge sent, at ``wall_s``."""
        if self._closed or self.error is not None:
            return
        if self._write(encode_record(stamp_us(wall_s), bytes(packet))):
            self.packets += 1
            self.sent_packets += 1

    def _write(self, chunk: bytes) -> bool:
        try:
            self._stream.write(chunk)
        except (OSError, ValueError) as exc:
            self._fail(exc)
            return False
        self.bytes += len(chunk)
        return True

    def _flush(self) -> None:
        try:
            self._stream.flush()
        except (OSError, ValueError) as exc:
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        self.error = f"{self.name}: recording stopped: {getattr(exc, 'strerror', None) or exc}"

    def close(self) -> None:
        """Flush and close; an incomplete packet of a byte stream is left out (counted)."""
        if self._closed:
            return
        self._closed = True
        self.skipped_bytes += len(self._pending)
        self._pending = b""
        try:
            self._stream.close()  # flushes first
        except (OSError, ValueError) as exc:
            if self.error is None:
                self._fail(exc)

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def summary(self) -> dict[str, object]:
        return {"file": self.name, "packets": self.packets, "sent_packets": self.sent_packets,
                "bytes": self.bytes,
                "skipped_bytes": self.skipped_bytes, "error": self.error}


def open_writer(path: str | Path, *, flush_every_s: float = 1.0) -> TlogWriter:
    """A writer on a new (or emptied) file; InputError at once if it cannot be written."""
    p = Path(path)
    try:
        stream = p.open("wb")
    except OSError as exc:
        raise InputError(f"--record {str(p)!r}: cannot write: {exc.strerror or exc}") from None
    return TlogWriter(stream, name=str(p), flush_every_s=flush_every_s)
