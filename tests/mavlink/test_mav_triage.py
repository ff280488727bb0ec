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


def test_newest_keeps_the_last_and_every_older_heartbeat() -> None:
    mav = _v2()
    hb = bytes(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav))
    atts = [bytes(mav.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)) for k in range(10)]
    batch = Newest(3)
    for d in [atts[0], hb, *atts[1:]]:
        batch.add(d)
    assert list(batch) == [hb, *atts[-3:]] and batch.superseded == 7
    with pytest.raises(ValueError):
        Newest(0)
