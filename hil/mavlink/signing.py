"""MAVLink 2 message signing, checked here rather than inside pymavlink.

pymavlink 2.4.50 records a stream's signature timestamp before it compares the
signature, so one forged packet with a far-future timestamp would make every
genuine packet after it look replayed. This checker updates a stream's
timestamp only after the signature matched. Pure apart from the wall clock
passed in (signature timestamps are wall time: 10 µs units since 2015-01-01).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

from hil.errors import InputError

SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)
EPOCH_2015_S = 1420070400.0
TICKS_PER_S = 100_000
# A stream seen for the first time may lag our clock by this much (the MAVLink spec's minute).
NEW_STREAM_SLACK_TICKS = 60 * TICKS_PER_S
KEY_LEN = 32


def wall_ticks(wall_s: float) -> int:
    return int((wall_s - EPOCH_2015_S) * TICKS_PER_S)


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte secret key from a file: 32 raw bytes, or 64 hex digits (whitespace ignored)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read signing key {p}: {exc.strerror}") from None
    if len(raw) == KEY_LEN:
        return raw
    try:
        text = raw.decode("ascii").strip()
        key = bytes.fromhex(text)
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_LEN:
        raise InputError(
            f"signing key {p}: must hold {KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits"
        )
    return key


def signature_of(key: bytes, packet_without_signature: bytes) -> bytes:
    """The 6-byte signature: SHA-256 of key + header…timestamp, truncated."""
    return hashlib.sha256(key + packet_without_signature).digest()[:6]


class SignatureChecker:
    """Accepts a packet only if signed with ``key`` and newer than its stream's last one."""

    def __init__(self, key: bytes, wall_clock: Callable[[], float]) -> None:
        if len(key) != KEY_LEN:
            raise InputError(f"signing key must be {KEY_LEN} bytes, not {len(key)}")
        self._key = bytes(key)
        self._wall_clock = wall_clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._newest = 0

    def check(self, packet: bytes) -> str | None:
        """None if acceptable, else the drop reason: unsigned, bad_signature, stale_signature."""
        if len(packet) < 10 or packet[0] != 0xFD or not packet[2] & SIGNED_FLAG:
            # MAVLink 1 cannot be signed at all.
            return "unsigned"
        if len(packet) < 12 + SIGNATURE_LEN:
            return "bad_signature"
        body, sig = packet[:-6], packet[-6:]
        if signature_of(self._key, body) != sig:
            return "bad_signature"
        link_id = packet[-SIGNATURE_LEN]
        stamp = int.from_bytes(packet[-12:-6], "little")
        stream = (link_id, packet[5], packet[6])
        last = self._streams.get(stream)
        if last is not None:
            if stamp <= last:
                return "stale_signature"
        else:
            now = max(self._newest, wall_ticks(self._wall_clock()))
            if stamp + NEW_STREAM_SLACK_TICKS < now:
                return "stale_signature"
        self._streams[stream] = stamp
        self._newest = max(self._newest, stamp)
        return None
