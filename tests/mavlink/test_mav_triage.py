"""Which datagrams a flooded poll decodes (hil.mavlink.triage): headers read exactly."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import all as mavlink2

from hil.mavlink.triage import Newest, carries_heartbeat


def _v2(signed: bool = False) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1
    return mav


def test_heartbeats_are_found_by_header_in_every_framing() -> None:
    for signed in (False, True):
        mav = _v2(signed)
        hb = bytes(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav))
        att = bytes(mav.attitude_encode(10, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))
        assert carries_heartbeat(hb) and not carries_heartbeat(att)
        # Several packets in one datagram: walked by their lengths (and signatures).
        assert carries_heartbeat(att + att + hb) and not carries_heartbeat(att + att)
    v1 = mavlink1.MAVLink(None, 1, 1)
    assert carries_heartbeat(bytes(v1.heartbeat_encode(1, 3, 0, 0, 4).pack(v1)))
    assert not carries_heartbeat(bytes(v1.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(v1)))
    # Junk (or junk before a heartbeat) is never kept for this reason.
    mav = _v2()
    hb = bytes(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav))
    assert not carries_heartbeat(b"\x00\x01garbage" + hb) and not carries_heartbeat(b"")
    assert not carries_heartbeat(hb[:8])  # cut short


def test_the_source_keeps_its_own_and_the_rest_compete_for_what_is_left() -> None:
    mav = _v2()
    other = mavlink2.MAVLink(None, 77, 1)
    hb = bytes(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav))
    ours = [bytes(mav.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)) for k in range(10)]
    theirs = [bytes(other.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(other))
              for k in range(10)]
    batch = Newest(keep=3, total=4, source=(1, 1))
    for d in [ours[0], hb, theirs[0], *ours[1:5], b"junk", *theirs[1:], *ours[5:], b"junk"]:
        batch.add(d)
    got = list(batch)
    # Ours: the heartbeat and the newest 3 attitudes, whatever the others. They fill the
    # total of 4, so nothing of theirs nor the junk is decoded.
    assert got == [hb, *ours[-3:]]
    assert batch.superseded == 7 + 10 + 2


def test_the_newest_of_each_kind_win_within_the_total_heartbeats_first_unlocked() -> None:
    mav, other = _v2(), mavlink2.MAVLink(None, 77, 1)
    beats = [bytes(other.heartbeat_encode(1, 3, 0, 0, 4).pack(other)) for _ in range(5)]
    atts = [bytes(mav.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)) for k in range(6)]
    batch = Newest(keep=4, total=6)
    for d in [*beats, *atts]:
        batch.add(d)
    # 4 of each kind kept; of those 8, 6 decoded: no source locked yet, so the heartbeats
    # first (the lock needs one), then the newest; in arrival order.
    assert list(batch) == [*beats[-4:], *atts[-2:]] and batch.superseded == 1 + 2 + 2
    locked = Newest(keep=4, total=6, source=(9, 9))  # another source: plain recency
    for d in [*beats, *atts]:
        locked.add(d)
    assert list(locked) == [beats[-2], beats[-1], *atts[-4:]]
    with pytest.raises(ValueError):
        Newest(0, 1)
