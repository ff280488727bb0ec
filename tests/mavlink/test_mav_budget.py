"""The poll's time budget (``[mavlink] poll_budget_s``): a flood cannot take the tick.

The feed's clock is passed in; here it is a fake one that moves a fixed step each
time it is read, and the feed reads it once per datagram read and once before each
decode it may skip: every decode after the first ``BUDGET_FLOOR`` (8), until the
budget is spent. With a budget of so many steps the poll's counts follow from that
alone: what it decoded, what it left and what it read. Real UDP on
127.0.0.1; nothing here times anything.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager

os.environ["MAVLINK20"] = "1"

import pytest
from pymavlink.dialects.v20 import all as mavlink2

from hil.errors import ConfigError
from hil.mavlink.feed import BUDGET_FLOOR, DRAIN_BUDGETS, MavlinkFeed
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.sender import MotionSender
from hil.mavlink.triage import MAX_NEWEST, Newest

STEP_S = 2.0**-17  # a power of two: every clock reading below is exact
BUDGET_STEPS = 64
LEVEL = (0.0, 0.0, 0.0)


class SteppingClock:
    """Seconds that advance ``STEP_S`` at every reading."""

    def __init__(self) -> None:
        self.t = 1024.0

    def __call__(self) -> float:
        self.t += STEP_S
        return self.t


@contextmanager
def _pair(budget_steps: int = BUDGET_STEPS) -> Iterator[tuple[MavlinkFeed, MotionSender]]:
    """A feed on the stepping clock and a sender to it, both closed after."""
    config = MavlinkConfig(poll_budget_s=budget_steps * STEP_S, stream_request=False)
    feed = MavlinkFeed("udpin:127.0.0.1:0", config, clock=SteppingClock())
    addr = feed.local_address
    assert addr is not None
    sender = MotionSender(f"udpout:127.0.0.1:{addr[1]}")
    try:
        yield feed, sender
    finally:
        sender.close()
        feed.close()


def _lock(feed: MavlinkFeed, sender: MotionSender) -> None:
    sender.heartbeat()
    end = time.monotonic() + 2.0
    while feed.source is None and time.monotonic() < end:
        feed.poll()
        time.sleep(0.002)
    assert feed.source == (1, 1)


def _send_attitudes(sender: MotionSender, ks: range) -> None:
    for k in ks:
        sender.send(sender.attitude(1.0 + k * 0.01, (k * 0.001, 0.0, 0.0), LEVEL))
    time.sleep(0.1)  # all of them in the socket before the poll


def _roll_tag(roll: float) -> int:
    return round(roll / 0.001)


def test_decoding_stops_at_the_budget_and_the_newest_sample_still_wins() -> None:
    with _pair(budget_steps=80) as (feed, sender):
        _lock(feed, sender)
        _send_attitudes(sender, range(60))
        s = feed.poll()
        # 60 reads, one step each, fit the 80 steps. The first 8 decodes read no clock;
        # then steps 61..79 leave time for 19 more; at step 80 the budget is spent and
        # the other 33 are left, except the newest, decoded anyway.
        assert BUDGET_FLOOR == 8
        assert s is not None and _roll_tag(s.attitude_rad[0]) == 59
        assert feed.accepted["ATTITUDE"] == 8 + 19 + 1
        assert feed.over_budget == 60 - 28 and feed.superseded == 32
        assert feed.budget_polls == 1
        summary = feed.summary()
        assert summary["over_budget"] == 32 and summary["superseded"] == 32
        assert summary["budget_polls"] == 1 and summary["drops_total"] == 0
        assert feed.ok and feed.poll() is None  # nothing new, and nothing lost


def test_a_poll_with_no_more_than_the_floor_is_decoded_whole_however_late() -> None:
    # A host that stalls the bridge inside an ordinary poll: the budget is long spent
    # (one step), yet the few datagrams waiting are all decoded, as on a calm host.
    # (Reading stops at DRAIN_BUDGETS budgets: 8 steps, the 8th read.)
    with _pair(budget_steps=1) as (feed, sender):
        _lock(feed, sender)
        _send_attitudes(sender, range(BUDGET_FLOOR))
        s = feed.poll()
        assert s is not None and _roll_tag(s.attitude_rad[0]) == BUDGET_FLOOR - 1
        assert feed.accepted["ATTITUDE"] == BUDGET_FLOOR
        assert feed.over_budget == feed.superseded == 0
        assert feed.budget_polls == 1  # it reached the budget, and left nothing for it


def test_with_room_in_the_budget_every_datagram_is_decoded() -> None:
    with _pair(budget_steps=1000) as (feed, sender):
        _lock(feed, sender)
        _send_attitudes(sender, range(40))
        s = feed.poll()
        assert s is not None and _roll_tag(s.attitude_rad[0]) == 39
        assert feed.accepted["ATTITUDE"] == 40
        assert feed.over_budget == feed.superseded == feed.budget_polls == 0


def test_reading_stops_at_drain_budgets_and_the_rest_waits_for_the_next_poll() -> None:
    with _pair(budget_steps=8) as (feed, sender):
        _lock(feed, sender)
        _send_attitudes(sender, range(100))
        first = feed.poll()
        # The 64th read spends DRAIN_BUDGETS (8) budgets of 8 steps: the first 8 of
        # those 64 and the newest are decoded (the budget was spent at the 8th read), the
        # 55 between are left, the other 36 stay in the socket.
        assert DRAIN_BUDGETS == 8
        assert first is not None and _roll_tag(first.attitude_rad[0]) == 63
        assert feed.accepted["ATTITUDE"] == 9 and feed.over_budget == 55
        second = feed.poll()
        # 36 reads, past the budget at the first clock reading after the floor: the
        # first 8 and the newest, the sender's last; 27 left.
        assert second is not None and _roll_tag(second.attitude_rad[0]) == 99
        assert feed.accepted["ATTITUDE"] == 18
        assert feed.over_budget == 55 + 27 and feed.budget_polls == 2
        # Every datagram sent is accounted for: decoded or left by the budget.
        assert feed.accepted["ATTITUDE"] + feed.over_budget == 100
        assert feed.loss_events == 0 and feed.ok


def test_a_flood_before_the_lock_still_locks_on_the_heartbeat() -> None:
    with _pair(budget_steps=8) as (feed, sender):
        sender.heartbeat()
        _send_attitudes(sender, range(100))
        # 64 reads (DRAIN_BUDGETS); the heartbeat is the first of the floor's 8 decodes:
        # locked at once, so the 7 attitudes after it are the vehicle's, and so is the
        # newest of the 64, marked before the lock as its sender's; 55 left.
        first = feed.poll()
        assert feed.source == (1, 1) and feed.over_budget == 55
        assert first is not None and _roll_tag(first.attitude_rad[0]) == 62
        s = feed.poll()
        assert s is not None and _roll_tag(s.attitude_rad[0]) == 99
        assert feed.drops["before_lock"] == 0  # none decoded before the lock, none wasted


def test_a_junk_flood_under_the_budget_never_hides_the_vehicle() -> None:
    with (_pair(budget_steps=180) as (feed, sender),
          socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk):
        _lock(feed, sender)
        addr = feed.local_address
        assert addr is not None
        for k in range(150):
            if k == 140:
                sender.send(sender.attitude(2.0, (0.25, 0.0, 0.0), LEVEL))
            else:
                junk.sendto(b"\x00" * 20, ("127.0.0.1", addr[1]))
        time.sleep(0.1)
        s = feed.poll()
        assert s is not None and s.attitude_rad[0] == pytest.approx(0.25, abs=1e-6)
        # 150 reads; of the junk the newest 64 compete (85 superseded at once), in arrival
        # order: the floor's 8 decodes, 29 more (steps 151..179), then the budget is
        # spent and the other 27 are left. The vehicle's sample among them (arrived 56th
        # of the 65) is decoded all the same.
        assert feed.drops["garbage"] == 8 + 29 and feed.over_budget == 27
        assert feed.superseded == 85 + 27 and feed.budget_polls == 1


def test_newest_marks_the_sources_newest_per_kind_and_at_most_max_newest() -> None:
    mav = mavlink2.MAVLink(None, 1, 1)
    att = [bytes(mav.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)) for k in range(5)]
    imu = [bytes(mav.scaled_imu_encode(k, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)) for k in range(3)]
    batch = Newest(keep=64, total=256, source=(1, 1))
    for d in [att[0], imu[0], att[1], att[2], imu[1], imu[2], att[3], att[4], b"junk"]:
        batch.add(d)
    got = list(batch.ordered())
    assert [d for d, _ in got][:8] == [att[0], imu[0], att[1], att[2], imu[1], imu[2],
                                       att[3], att[4]]
    assert [d for d, newest in got if newest] == [imu[2], att[4]]  # the junk is nobody's
    # A sender making up kinds under the vehicle's id gets MAX_NEWEST of them, the newest.
    many = Newest(keep=64, total=256, source=(1, 1))
    kinds = [bytes(mav.attitude_encode(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)) * (k + 1)
             for k in range(MAX_NEWEST + 4)]
    for d in kinds:
        many.add(d)
    assert [d for d, newest in many.ordered() if newest] == kinds[-MAX_NEWEST:]


@pytest.mark.parametrize("value", [0.0, -0.001, 0.06])
def test_the_budget_is_validated(value: float) -> None:
    with pytest.raises(ConfigError, match=r"mavlink\.poll_budget_s = .*must be in \(0, 0\.05\]"):
        dataclasses.replace(MavlinkConfig(), poll_budget_s=value)
