"""Fuzzing the MAVLink side: the pure decoders on every motion message, and the feed over a
real loopback socket with and without signing. Nothing raises; whatever the feed passes on
is finite and within its bounds; with signing on, nothing unsigned, wrongly signed or
replayed is ever accepted.

Packets are built with pymavlink's dialect directly (tests/fuzz/mavgen.py), not with the
project's sender."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import all as mav2

from hil.mavlink.decode import (
    ANGLE_SLACK_RAD,
    MAX_RATE_RAD_S,
    MAX_SPECIFIC_FORCE_M_S2,
    MAX_SPEED_M_S,
    Drop,
    Reading,
    VehicleSample,
    decode,
)
from hil.mavlink.feed import FALLBACK_ATTITUDE, FORCE_PRIORITY, MavlinkFeed
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.signing import NEW_STREAM_SLACK_TICKS, TICKS_PER_S, wall_ticks
from hil.mavlink.triage import JUNK_TAIL, Newest, carries_heartbeat, headers
from tests.fuzz.mavgen import Link, Motion, Packer, drain_to_sentinel, encode, motions

# Exact counts need every datagram decoded: a poll's time budget (test_mav_budget.py)
# would leave some undecoded on a busy host, so here it is as long as allowed.
CONFIG = MavlinkConfig(poll_budget_s=0.05)
OWN = (CONFIG.system_id, CONFIG.component_id)
KEY = bytes(range(7, 39))
WRONG_KEY = bytes(range(8, 40))


def finite(*vs: float) -> bool:
    return all(math.isfinite(v) for v in vs)


ATTITUDE_SOURCES = frozenset({"ATTITUDE", "ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION",
                              "SIM_STATE", FALLBACK_ATTITUDE})


def check_sample(s: VehicleSample) -> None:
    assert finite(*s.attitude_rad, *s.rates_rad_s, *s.specific_force_m_s2)
    assert s.force_source in (*FORCE_PRIORITY, "gravity")
    assert s.attitude_source in ATTITUDE_SOURCES
    assert s.landed in (None, True, False)
    assert all(abs(a) <= math.pi + ANGLE_SLACK_RAD for a in s.attitude_rad)
    assert abs(s.attitude_rad[1]) <= math.pi / 2 + ANGLE_SLACK_RAD
    assert all(abs(r) <= MAX_RATE_RAD_S for r in s.rates_rad_s)
    assert math.hypot(*s.specific_force_m_s2) <= MAX_SPECIFIC_FORCE_M_S2 * (1 + 1e-9)
    if s.velocity_ned_m_s is not None:
        assert finite(*s.velocity_ned_m_s) and max(map(abs, s.velocity_ned_m_s)) <= MAX_SPEED_M_S


# --- the decoders, on messages as they come off the wire ----------------------------------


def on_the_wire(m: Motion) -> object:
    """Packed and parsed back: float32 rounding and all, as the feed would see it."""
    sender, parser = mav2.MAVLink(None, 1, 1), mav2.MAVLink(None, *OWN)
    (msg,) = parser.parse_buffer(bytearray(encode(sender, m, 1.0).pack(sender)))
    return msg


@given(motions())
@settings(max_examples=400)
def test_decoders_give_a_bounded_reading_or_a_drop(m: Motion) -> None:
    msg = on_the_wire(m)
    out = decode(msg)
    if isinstance(out, Drop):
        return
    assert isinstance(out, Reading) and out.message == m.kind
    if out.attitude_rad is not None:
        # Every attitude comes with its rates but AHRS2's, which has none.
        assert (out.rates_rad_s is None) == (m.kind == "AHRS2")
        att = out.attitude_rad
        assert finite(*att) and abs(att[0]) <= math.pi + ANGLE_SLACK_RAD
        assert abs(att[1]) <= math.pi / 2 + ANGLE_SLACK_RAD and abs(att[2]) <= math.pi + ANGLE_SLACK_RAD
    if out.rates_rad_s is not None:
        assert finite(*out.rates_rad_s) and max(map(abs, out.rates_rad_s)) <= MAX_RATE_RAD_S
    if out.specific_force_m_s2 is not None:
        assert finite(*out.specific_force_m_s2)
        assert math.hypot(*out.specific_force_m_s2) <= MAX_SPECIFIC_FORCE_M_S2 * (1 + 1e-9)
    if out.velocity_ned_m_s is not None:
        assert finite(*out.velocity_ned_m_s)
        assert max(map(abs, out.velocity_ned_m_s)) <= MAX_SPEED_M_S
    if out.position_ned_m is not None:
        assert finite(*out.position_ned_m)
    # Every field the reading was made from was finite on the wire.
    if m.kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION", "HIGHRES_IMU",
                  "LOCAL_POSITION_NED"):
        assert finite(*m.fields[0], *m.fields[1])
    if m.kind == "AHRS2":
        assert finite(*m.fields[0])
    # The IMUs in mG and mrad/s: the reading is the wire's integers, scaled.
    if m.kind in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU"):
        assert out.specific_force_m_s2 == pytest.approx(
            tuple(c * 9.80665e-3 for c in m.fields[0]))
        assert out.rates_rad_s == pytest.approx(tuple(c * 1e-3 for c in m.fields[1]))
    # HIL_STATE_QUATERNION's velocity is the wire's cm/s; its accelerations are not read.
    if m.kind == "HIL_STATE_QUATERNION":
        assert out.velocity_ned_m_s == pytest.approx(tuple(c * 1e-2 for c in m.fields[2]))
        assert out.specific_force_m_s2 is None
    # The landed state: only EXTENDED_SYS_STATE has one, and only 1..4 say it.
    if m.kind == "EXTENDED_SYS_STATE":
        assert out.landed is {1: True, 2: False, 3: False, 4: False}.get(m.fields[1])
    else:
        assert out.landed is None


# --- the triage of a poll's datagrams (hil/mavlink/triage.py) ------------------------------

packets = st.tuples(st.booleans(), st.sampled_from(["plain", "signed", "mavlink1"]), motions())


def packet(heartbeat: bool, form: str, m: Motion) -> bytes:
    p = Packer(1, key=KEY if form == "signed" else None)
    msg = p.mav.heartbeat_encode(1, 3, 0, 0, 4) if heartbeat else encode(p.mav, m, 1.0)
    return p.pack(msg, mavlink1=form == "mavlink1")


@given(st.binary(max_size=300))
@settings(max_examples=300)
def test_triage_reads_any_bytes(blob: bytes) -> None:
    kind = headers(blob)
    # At most 16 packets and one junk tail, and the tail only last; nothing read as a
    # heartbeat but a header that says so.
    assert len(kind) <= 17 and JUNK_TAIL not in kind[:-1]
    assert all(0 <= s < 256 and 0 <= c < 256 and 0 <= m < 1 << 24
               for s, c, m in kind if (s, c, m) != JUNK_TAIL)
    assert carries_heartbeat(blob) == any(h != JUNK_TAIL and h[2] == 0 for h in kind)
    assert (kind == ()) == (blob == b"")


@given(st.lists(packets, min_size=1, max_size=4), st.binary(max_size=8))
@settings(max_examples=200)
def test_triage_finds_the_heartbeat_in_whole_packets(parts: list[tuple[bool, str, Motion]],
                                                     tail: bytes) -> None:
    datagram = b"".join(packet(*p) for p in parts)
    # A junk tail may hide nothing before it: the walk reads whole packets first.
    assert carries_heartbeat(datagram + tail) >= any(hb for hb, _, _ in parts)
    assert carries_heartbeat(datagram) == any(hb for hb, _, _ in parts)


@given(st.integers(1, 6), st.integers(1, 30), st.booleans(),
       st.lists(st.one_of(st.binary(max_size=40), packets.map(lambda p: packet(*p))), max_size=20))
@settings(max_examples=200)
def test_triage_keeps_the_newest_of_each_kind_in_order(keep: int, total: int, locked: bool,
                                                       datagrams: list[bytes]) -> None:
    source = (1, 1) if locked else None
    batch = Newest(keep, total, source)
    for d in datagrams:
        batch.add(d)
    got = list(batch)
    kinds = [headers(d) for d in datagrams]

    def ours(k: tuple[tuple[int, int, int], ...]) -> bool:
        return source is not None and bool(k) and all((s, c) == source for s, c, _ in k)
    # Per kind, the newest `keep`; the vehicle's all decoded, the rest newest-first to `total`.
    kept = [i for i, k in enumerate(kinds) if sum(1 for j in range(i + 1, len(kinds))
                                                  if kinds[j] == k) < keep]
    mine = [i for i in kept if ours(kinds[i])]
    # unlocked, heartbeats go first among the rest; then the newest
    rest = sorted((i for i in kept if not ours(kinds[i])), reverse=True,
                  key=lambda i: (source is None and carries_heartbeat(datagrams[i]), i))
    chosen = sorted(mine + rest[:max(0, total - len(mine))])
    assert got == [datagrams[i] for i in chosen]  # in arrival order
    assert batch.superseded == len(datagrams) - len(chosen)


# --- the feed over loopback, signing off ---------------------------------------------------

datagram_parts = st.one_of(
    st.tuples(st.just("motion"), motions()),
    st.tuples(st.just("motion"), motions()),
    st.tuples(st.just("raw"), st.binary(min_size=1, max_size=280)),
    st.tuples(st.just("truncated"), st.tuples(motions(), st.integers(1, 40))),
    st.tuples(st.just("crc"), st.tuples(motions(), st.integers(0, 40))),
    st.tuples(st.just("mavlink1"), motions()),
    st.tuples(st.just("heartbeat"), st.integers(1, 255)),
    st.tuples(st.just("other"), st.tuples(st.integers(1, 255), motions())),
)
datagrams = st.lists(st.lists(datagram_parts, min_size=1, max_size=3), min_size=3, max_size=30)


def build(part: tuple[str, Any], vehicle: Packer, t_s: float) -> bytes:
    kind, v = part
    if kind == "motion":
        return vehicle.motion(v, t_s)
    if kind == "raw":
        return bytes(v)
    if kind == "truncated":
        return vehicle.motion(v[0], t_s)[:-v[1]]
    if kind == "crc":
        b = bytearray(vehicle.motion(v[0], t_s))
        b[v[1] % len(b)] ^= 0x5A
        return bytes(b)
    if kind == "mavlink1":
        return vehicle.motion(v, t_s, mavlink1=True)
    if kind == "heartbeat":
        return Packer(v).heartbeat()
    return Packer(v[0], 7).motion(v[1], t_s)


# keep 3: most of a batch is read in one poll and triaged, only the newest 3 of each kind
# decoded. (The total cap stays: a batch is far below it. With a cap below the batch, the
# vehicle's first heartbeat may be crowded out by newer ones, and the lock go elsewhere:
# the triage's own tests cover the cap.)
@pytest.mark.parametrize("keep", [CONFIG.max_decode_per_kind, 3])
@given(batch=datagrams)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_feed_survives_anything(keep: int, batch: list[list[tuple[str, Any]]]) -> None:
    config = dataclasses.replace(CONFIG, max_decode_per_kind=keep)
    with MavlinkFeed("udpin:127.0.0.1:0", config, clock=time.monotonic) as feed:
        link = Link(feed)
        vehicle = Packer(1)
        try:
            link.send(vehicle.heartbeat())
            for k, parts in enumerate(batch):
                link.send(b"".join(build(p, vehicle, 0.01 * (k + 1)) for p in parts))
            link.send(vehicle.sentinel())
            drain_to_sentinel(feed, check_sample)
        finally:
            link.close()
        assert feed.source == (1, 1)  # the first vehicle heartbeat locked, nothing else
        assert feed.drops["unsigned"] == feed.drops["bad_signature"] == 0


# --- the feed over loopback, signing on ----------------------------------------------------

WALL_S = 1.75e9  # the feed's wall clock, fixed: signature timestamps are relative to it
NOW_TICKS = wall_ticks(WALL_S)
MODES = ("good", "good", "good", "unsigned", "mavlink1", "wrong_key", "flipped", "replay",
         "stale")


@dataclass(frozen=True)
class Op:
    mode: str
    system_id: int  # 1: the vehicle the feed locks on; 2: another one
    link_id: int
    step_ticks: int  # a good packet's timestamp after its stream's last (or from now, new)
    heartbeat: bool  # a HEARTBEAT rather than an ATTITUDE


ops = st.lists(st.builds(Op, st.sampled_from(MODES), st.sampled_from([1, 1, 2]),
                         st.sampled_from([0, 1]),
                         st.one_of(st.integers(1, 3), st.integers(-70 * TICKS_PER_S, 70 * TICKS_PER_S)),
                         st.booleans()),
               min_size=3, max_size=30)


class SigningModel:
    """The MAVLink 2 signing rules as the spec gives them, to predict the feed's verdicts:
    a stream (link, system, component) must move forward; a new one may lag the newest
    time seen (ours or any accepted stamp) by a minute at most."""

    def __init__(self) -> None:
        self.last: dict[tuple[int, int, int], int] = {}
        self.newest = NOW_TICKS

    def stamp_for(self, op: Op) -> int:
        last = self.last.get((op.link_id, op.system_id, 1))
        base = NOW_TICKS if last is None else last
        return max(0, base + op.step_ticks)

    def verdict(self, stream: tuple[int, int, int], stamp: int) -> str | None:
        last = self.last.get(stream)
        if last is not None and stamp <= last:
            return "stale_signature"
        if last is None and stamp + NEW_STREAM_SLACK_TICKS < self.newest:
            return "stale_signature"
        self.last[stream] = stamp
        self.newest = max(self.newest, stamp)
        return None


@given(ops)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_signed_feed_accepts_only_good_fresh_signatures(batch: list[Op]) -> None:
    # Exact counts need every datagram decoded: fewer than one poll's decode limits.
    assert len(batch) + 2 <= min(CONFIG.max_decode_per_poll, CONFIG.max_decode_per_kind)
    model = SigningModel()
    expected = {"unsigned": 0, "bad_signature": 0, "stale_signature": 0}
    accepted = 0  # ATTITUDEs from the locked vehicle that pass the signature check
    sent_good: list[bytes] = []
    with MavlinkFeed("udpin:127.0.0.1:0", CONFIG, clock=time.monotonic, signing_key=KEY,
                     wall_clock=lambda: WALL_S) as feed:
        link = Link(feed)
        try:
            hb = Packer(1, key=KEY, link_id=0).heartbeat(stamp=NOW_TICKS)
            assert model.verdict((0, 1, 1), NOW_TICKS) is None
            link.send(hb)
            for k, op in enumerate(batch):
                t_s = 0.01 * (k + 1)
                key = WRONG_KEY if op.mode == "wrong_key" else KEY
                signer = Packer(op.system_id, key=None if op.mode in ("unsigned", "mavlink1") else key,
                                link_id=op.link_id)
                msg = (signer.mav.heartbeat_encode(1, 3, 0, 0, 4) if op.heartbeat else
                       signer.mav.attitude_encode(int(t_s * 1000), 0.1, 0.05, 0.2, 0.0, 0.0, 0.0))
                stream = (op.link_id, op.system_id, 1)
                if op.mode == "replay" and sent_good:
                    data = sent_good[op.step_ticks % len(sent_good)]
                    expected["stale_signature"] += 1
                elif op.mode in ("unsigned", "mavlink1"):
                    data = signer.pack(msg, mavlink1=op.mode == "mavlink1")
                    expected["unsigned"] += 1
                elif op.mode in ("wrong_key", "flipped"):
                    signed = bytearray(signer.pack(msg, stamp=model.stamp_for(op)))
                    if op.mode == "flipped":
                        signed[-1 - op.step_ticks % 6] ^= 0x01  # one bit of the signature itself
                    data = bytes(signed)
                    expected["bad_signature"] += 1
                else:  # good, or good but older than its stream allows
                    stamp = model.stamp_for(op)
                    if op.mode == "stale":
                        stamp = max(0, stamp - 2 - abs(op.step_ticks))
                    data = signer.pack(msg, stamp=stamp)
                    reason = model.verdict(stream, stamp)
                    if reason is None:
                        sent_good.append(data)
                        accepted += not op.heartbeat and op.system_id == 1
                    else:
                        expected[reason] += 1
                link.send(data)
            # The sentinel on its own stream, fresh whatever was accepted before it.
            stamp = model.newest + 1
            assert model.verdict((5, 1, 1), stamp) is None
            link.send(Packer(1, key=KEY, link_id=5).sentinel(stamp=stamp))
            drain_to_sentinel(feed, check_sample)
        finally:
            link.close()
        assert feed.source == (1, 1)
        got = {reason: feed.drops[reason] for reason in expected}
        assert got == expected, feed.summary()
        # Every good ATTITUDE of the locked vehicle got through (plus the sentinel), and so
        # nothing else did; the other vehicle's were dropped after their signature passed.
        assert feed.accepted == {"ATTITUDE": accepted + 1}, feed.summary()
