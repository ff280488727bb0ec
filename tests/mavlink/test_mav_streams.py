"""Asking the vehicle for data: the pure StreamRequester, then the feed against a tiny
autopilot double on 127.0.0.1 (UDP and a TCP server) that streams only when asked.

The feed's clock is a stepped fake advanced 20 ms per round of the pump, so its
timeouts (acks, silence, heartbeat gaps) count rounds, not wall time; the sockets
are real.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.errors import ConfigError, InputError
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.link import TcpLink
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.signing import SignatureChecker, wall_ticks
from hil.mavlink.streams import (
    MAV_CMD_SET_MESSAGE_INTERVAL,
    REBOOT_CONFIRM,
    StreamRequester,
    wanted_messages,
)

VEHICLE = (1, 1)
OWN = (250, 191)
ACCEPTED, DENIED, UNSUPPORTED, FAILED = 0, 2, 3, 4
ATTITUDE_ID = 30
EXTRA1 = mavlink2.MAV_DATA_STREAM_EXTRA1
DT = 0.02


def ack(result: int, command: int = MAV_CMD_SET_MESSAGE_INTERVAL, target: tuple[int, int] = OWN
        ) -> Any:
    return mavlink2.MAVLink_command_ack_message(command, result, 0, 0, *target)


def commands(out: list[Any]) -> list[Any]:
    return [m for m in out if m.get_type() == "COMMAND_LONG"]


def streams(out: list[Any]) -> list[Any]:
    return [m for m in out if m.get_type() == "REQUEST_DATA_STREAM"]


# --- the pure state machine ------------------------------------------------------------


def started(config: MavlinkConfig | None = None, now: float = 0.0) -> StreamRequester:
    r = StreamRequester(config or MavlinkConfig())
    r.heartbeat(VEHICLE, now)
    return r


def test_asks_each_message_once_one_at_a_time_and_records_the_acks() -> None:
    r = started()
    wanted = wanted_messages(MavlinkConfig())
    answers = {"HIGHRES_IMU": DENIED, "HIL_STATE_QUATERNION": FAILED}
    asked: list[tuple[int, float]] = []
    now = 0.0
    for _ in range(len(wanted)):
        out = r.due(now, can_send=True)
        assert len(out) == 1, out  # one in flight: an ack names no message
        (cmd,) = commands(out)
        assert (cmd.target_system, cmd.target_component) == VEHICLE
        assert cmd.command == MAV_CMD_SET_MESSAGE_INTERVAL and cmd.confirmation == 0
        asked.append((int(cmd.param1), cmd.param2))
        assert r.due(now + 0.1, can_send=True) == []  # waiting for the answer
        name = wanted[len(asked) - 1].name
        r.ack(ack(answers.get(name, ACCEPTED)), OWN, now + 0.1)
        now += 0.2
    assert asked == [(w.msg_id, 1e6 / w.rate_hz) for w in wanted]
    assert asked[0] == (ATTITUDE_ID, 20_000.0)  # 50 Hz
    assert dict(asked)[2] == 1e6  # SYSTEM_TIME at 1 Hz
    assert r.due(now, can_send=True) == []  # nothing to fall back on: all answered
    assert r.settled and r.commands_sent == len(wanted) and r.acks == len(wanted)
    results = r.results()
    assert results["ATTITUDE"] == "accepted" and results["HIGHRES_IMU"] == "denied"
    assert results["HIL_STATE_QUATERNION"] == "failed"
    text = r.describe()
    assert text.startswith("asked SET_MESSAGE_INTERVAL for ATTITUDE,ATTITUDE_QUATERNION,")
    assert "at 50 Hz, SYSTEM_TIME,EXTENDED_SYS_STATE at 1 Hz" in text
    assert "denied HIGHRES_IMU" in text and "failed HIL_STATE_QUATERNION" in text
    assert "REQUEST_DATA_STREAM" not in text


def test_retries_then_gives_up_and_falls_back_to_data_streams_when_nothing_answers() -> None:
    config = MavlinkConfig()
    r = started(config)
    first = commands(r.due(0.0, can_send=True))
    tries = [first[0]]
    now = 0.0
    while len(tries) < config.stream_tries:
        now += config.stream_ack_timeout_s
        out = commands(r.due(now, can_send=True))
        assert [int(c.param1) for c in out] == [ATTITUDE_ID]
        tries += out
    assert [c.confirmation for c in tries] == list(range(config.stream_tries))
    now += config.stream_ack_timeout_s
    out = r.due(now, can_send=True)
    # Not one ack: every message is given up at once, and the data streams asked.
    assert commands(out) == []
    asked = {(m.req_stream_id, m.req_message_rate, m.start_stop) for m in streams(out)}
    assert asked == {(EXTRA1, 50, 1), (mavlink2.MAV_DATA_STREAM_RAW_SENSORS, 50, 1),
                     (mavlink2.MAV_DATA_STREAM_POSITION, 50, 1),
                     (mavlink2.MAV_DATA_STREAM_EXTRA3, 1, 1)}
    assert all((m.target_system, m.target_component) == VEHICLE for m in streams(out))
    assert set(r.results().values()) == {"no_ack"}
    # Unanswered by design: sent stream_tries times, spaced, then never again.
    rounds = 1
    for _ in range(50):
        now += 0.1
        rounds += bool(streams(r.due(now, can_send=True)))
    assert rounds == config.stream_tries and r.settled
    assert "REQUEST_DATA_STREAM EXTRA1 at 50 Hz" in r.describe()


def test_unsupported_sends_every_message_to_the_data_streams() -> None:
    r = started()
    r.due(0.0, can_send=True)
    r.ack(ack(UNSUPPORTED), OWN, 0.01)
    out = r.due(0.02, can_send=True)
    assert commands(out) == [] and EXTRA1 in {m.req_stream_id for m in streams(out)}
    assert set(r.results().values()) == {"unsupported"}


def test_unsupported_after_an_accepted_message_is_that_message_only() -> None:
    r = started()
    r.due(0.0, can_send=True)
    r.ack(ack(ACCEPTED), OWN, 0.01)  # ATTITUDE: the command is known
    r.due(0.02, can_send=True)
    r.ack(ack(UNSUPPORTED), OWN, 0.03)  # ATTITUDE_QUATERNION: that message only
    results = r.results()
    assert results["ATTITUDE_QUATERNION"] == "unsupported" and results["HIGHRES_IMU"] == "waiting"
    assert [int(c.param1) for c in commands(r.due(0.04, can_send=True))] == [105]


def test_one_unanswered_message_among_answered_ones_falls_back_alone() -> None:
    config = dataclasses.replace(MavlinkConfig(), stream_messages="ATTITUDE,HIGHRES_IMU,RAW_IMU",
                                 stream_slow_messages="")
    r = started(config)
    now = 0.0
    r.due(now, can_send=True)
    r.ack(ack(ACCEPTED), OWN, now)  # ATTITUDE
    r.due(now, can_send=True)
    r.ack(ack(ACCEPTED), OWN, now)  # HIGHRES_IMU
    out = r.due(now, can_send=True)  # RAW_IMU, never answered
    assert [int(c.param1) for c in commands(out)] == [27]
    sent: list[Any] = []
    for _ in range(config.stream_tries + 1):
        now += config.stream_ack_timeout_s
        sent += r.due(now, can_send=True)
    assert r.results() == {"ATTITUDE": "accepted", "HIGHRES_IMU": "accepted", "RAW_IMU": "no_ack"}
    assert {(m.req_stream_id, m.req_message_rate) for m in streams(sent)} == {
        (mavlink2.MAV_DATA_STREAM_RAW_SENSORS, 50)}


def test_acks_for_others_and_for_other_commands_are_not_taken() -> None:
    r = started()
    r.due(0.0, can_send=True)
    r.ack(ack(ACCEPTED, target=(255, 190)), OWN, 0.01)  # a ground station's answer
    r.ack(ack(ACCEPTED, command=400), OWN, 0.01)  # another command
    assert r.results()["ATTITUDE"] == "asking" and r.acks == 0
    r.ack(ack(ACCEPTED, target=(0, 0)), OWN, 0.02)  # MAVLink 1 style: no target, ours
    assert r.results()["ATTITUDE"] == "accepted"
    r.ack(ack(ACCEPTED), OWN, 0.03)  # nothing in flight
    assert r.stray_acks == 1


def answer_all(r: StreamRequester, now: float) -> int:
    n = 0
    while True:
        out = commands(r.due(now, can_send=True))
        if not out:
            return n
        n += 1
        r.ack(ack(ACCEPTED), OWN, now)


def test_asked_again_after_a_reboot_told_by_a_heartbeat_gap() -> None:
    config = MavlinkConfig()
    r = started(config)
    n = answer_all(r, 0.0)
    assert n == len(r.wanted) and r.rounds == 1
    for k in range(1, 5):  # 1 Hz heartbeats: nothing to ask again
        r.heartbeat(VEHICLE, float(k))
    assert answer_all(r, 5.0) == 0
    r.heartbeat(VEHICLE, 4.0 + config.vehicle_timeout_s + 0.5)
    assert r.rounds == 2 and "without a heartbeat" in r.reasks[-1][1]
    assert answer_all(r, 8.0) == n


def test_asked_again_after_boot_time_goes_back_but_not_for_one_stray_packet() -> None:
    r = started()
    n = answer_all(r, 0.0)
    for t_ms in range(100_000, 101_000, 20):
        assert not r.boot_time(t_ms, 1.0)
    # One old packet (a replay, a fault) then the series goes on: no reboot.
    assert not r.boot_time(40_000, 1.0)
    assert not r.boot_time(101_000, 1.0)
    assert not r.boot_time(100_500, 1.0)  # within the reorder tolerance
    assert r.rounds == 1
    # A new series from near zero, confirmed by REBOOT_CONFIRM messages in a row.
    results = [r.boot_time(t_ms, 2.0) for t_ms in range(300, 300 + 20 * REBOOT_CONFIRM, 20)]
    assert results == [False] * (REBOOT_CONFIRM - 1) + [True]
    assert r.rounds == 2 and "rebooted" in r.reasks[-1][1]
    assert answer_all(r, 2.0) == n
    assert not r.boot_time(400, 2.1)  # the new series is the one followed now


def test_a_reboot_before_the_first_heartbeat_starts_nothing() -> None:
    # --source SYS:COMP locks without a heartbeat: boot times come, asking waits.
    r = StreamRequester(MavlinkConfig())
    for t_ms in (50_000, 50_020, 100, 120, 140, 160):
        assert not r.boot_time(t_ms, 1.0)
    assert r.rounds == 0 and r.reasks == []


def test_after_a_link_returns_it_asks_at_the_next_heartbeat() -> None:
    r = started()
    n = answer_all(r, 0.0)
    r.link_restored(5.0)
    assert r.due(5.0, can_send=True) == [] and "next heartbeat" in r.describe()
    r.heartbeat(VEHICLE, 5.5)
    assert r.rounds == 2 and r.reasks[-1][1] == "link back"
    assert answer_all(r, 5.5) == n


def test_silent_when_disabled_before_a_vehicle_and_while_it_cannot_send() -> None:
    off = StreamRequester(MavlinkConfig(stream_request=False))
    off.heartbeat(VEHICLE, 0.0)
    assert all(off.due(t, can_send=True) == [] for t in (0.0, 1.0, 10.0))
    assert off.describe() == "asked nothing (stream requests off)"
    r = StreamRequester(MavlinkConfig())
    assert r.due(0.0, can_send=True) == []  # no vehicle yet
    r.heartbeat(VEHICLE, 0.0)
    assert all(r.due(t, can_send=False) == [] for t in (0.0, 1.0, 10.0))
    assert r.commands_sent == 0 and "cannot send" in r.describe(can_send=False)
    assert len(commands(r.due(10.0, can_send=True))) == 1


def test_config_refuses_bad_message_lists() -> None:
    with pytest.raises(ConfigError):
        MavlinkConfig(stream_messages="")
    with pytest.raises(ConfigError):
        MavlinkConfig(stream_messages="ATTITUDE;HIGHRES_IMU")
    with pytest.raises(ConfigError):
        MavlinkConfig(stream_rate_hz=0.0)
    with pytest.raises(ConfigError):
        MavlinkConfig(tcp_reconnect_min_s=2.0, tcp_reconnect_max_s=1.0)
    with pytest.raises(ConfigError, match="ATTITUD"):
        StreamRequester(MavlinkConfig(stream_messages="ATTITUD"))
    with pytest.raises(ConfigError, match="twice"):
        StreamRequester(MavlinkConfig(stream_messages="ATTITUDE,attitude"))
    # Refused before a socket opens: the feed builds its requester first.
    with pytest.raises(InputError):
        MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(stream_messages="NOPE"),
                    clock=time.monotonic)


# --- the autopilot double ------------------------------------------------------------------


class Autopilot:
    """A vehicle that sends HEARTBEAT at 1 Hz and streams only what it is asked for, as
    ArduPilot does with its SRn_* rates at zero. Stepped by the test, 20 ms per step.

    ``answer``: the COMMAND_ACK result for SET_MESSAGE_INTERVAL, or None for none at all;
    ``deny``: message ids answered DENIED; ``default_attitude_hz``: ATTITUDE sent unasked
    (as PX4's default streams), so a reboot shows in the boot time.
    """

    def __init__(self, connection: str, *, answer: int | None = ACCEPTED,
                 deny: frozenset[int] = frozenset(), default_attitude_hz: float = 0.0,
                 stream: bool = True) -> None:
        self.conn: Any = mavutil.mavlink_connection(connection, source_system=1,
                                                    source_component=1)
        self.mav = mavlink2.MAVLink(self.conn, 1, 1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.answer = answer
        self.deny = deny
        self.default_attitude_hz = default_attitude_hz
        self.stream = stream  # False: asked or not, it sends heartbeats only
        self.heartbeats_on = True
        self.asked: list[tuple[int, float]] = []  # every SET_MESSAGE_INTERVAL
        self.command_packets: list[bytes] = []  # each as it came, signature and all
        self.data_streams: dict[int, int] = {}
        self.gcs_heartbeats: list[tuple[int, int, int, int]] = []  # sys, comp, type, autopilot
        self.sent_attitudes = 0
        self.reboot()

    @property
    def port(self) -> int:
        sock = getattr(self.conn, "listen", None) or self.conn.port
        return int(sock.getsockname()[1])

    def reboot(self) -> None:
        """Boot time from zero; everything asked forgotten."""
        self.boot_ms = 0
        self.intervals: dict[int, float] = {}
        self.data_streams = {}
        self._next_beat_ms = 0
        self._next_attitude_ms = 0

    def close(self) -> None:
        self.conn.close()

    def step(self) -> None:
        self._read()
        if self.heartbeats_on and self.boot_ms >= self._next_beat_ms:
            self._next_beat_ms += 1000
            self.mav.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING,
                                    mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)
        period_ms = self._attitude_period_ms()
        if period_ms is not None and self.boot_ms >= self._next_attitude_ms:
            self._next_attitude_ms = self.boot_ms + period_ms
            self.mav.attitude_send(self.boot_ms, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0)
            self.sent_attitudes += 1
        self.boot_ms += int(DT * 1000)

    def _attitude_period_ms(self) -> int | None:
        if self.stream and self.intervals.get(ATTITUDE_ID, 0) > 0:
            return max(1, int(self.intervals[ATTITUDE_ID] / 1000))
        if self.stream and self.data_streams.get(EXTRA1, 0) > 0:
            return max(1, 1000 // self.data_streams[EXTRA1])
        if self.default_attitude_hz > 0:
            return int(1000 / self.default_attitude_hz)
        return None

    def _read(self) -> None:
        while True:
            try:
                data = self.conn.recv(4096)
            except OSError:
                return
            if not data:
                return
            for msg in self.parser.parse_buffer(bytearray(data)) or ():
                self._handle(msg)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.gcs_heartbeats.append((msg.get_srcSystem(), msg.get_srcComponent(),
                                        msg.type, msg.autopilot))
        elif kind == "COMMAND_LONG" and msg.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            if (msg.target_system, msg.target_component) != (1, 1):
                return
            self.command_packets.append(bytes(msg.get_msgbuf()))
            self.asked.append((int(msg.param1), msg.param2))
            if self.answer is None:
                return
            result = DENIED if int(msg.param1) in self.deny else self.answer
            if result == ACCEPTED:
                self.intervals[int(msg.param1)] = msg.param2
            self.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                      msg.get_srcComponent())
        elif kind == "REQUEST_DATA_STREAM" and msg.target_system == 1:
            self.data_streams[msg.req_stream_id] = msg.req_message_rate


class Clock:
    def __init__(self) -> None:
        self.t = 500.0

    def __call__(self) -> float:
        return self.t


def run(feed: MavlinkFeed, clock: Clock, vehicle: Autopilot | None, until: Callable[[], bool],
        rounds: int = 1500) -> bool:
    """Step the vehicle, poll the feed, advance the clock 20 ms; until ``until()``."""
    for _ in range(rounds):
        if vehicle is not None:
            vehicle.step()
        time.sleep(0.001)  # loopback delivery is fast, not instantaneous
        feed.poll()
        clock.t += DT
        if until():
            return True
    return False


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def udp(clock: Clock) -> Iterator[tuple[MavlinkFeed, Callable[..., Autopilot]]]:
    feed = MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), clock=clock)
    addr = feed.local_address
    assert addr is not None
    made: list[Autopilot] = []

    def vehicle(**kw: Any) -> Autopilot:
        v = Autopilot(f"udpout:127.0.0.1:{addr[1]}", **kw)
        made.append(v)
        return v

    yield feed, vehicle
    for v in made:
        v.close()
    feed.close()


def test_a_vehicle_that_streams_only_when_asked_is_followed(
    udp: tuple[MavlinkFeed, Callable[..., Autopilot]], clock: Clock
) -> None:
    feed, make = udp
    v = make(deny=frozenset({115}))  # HIL_STATE_QUATERNION: not on this vehicle
    assert run(feed, clock, v, lambda: feed.ok and feed.streams.settled)
    assert feed.accepted["ATTITUDE"] > 0 and v.sent_attitudes > 0
    asked = dict(v.asked)
    assert asked[ATTITUDE_ID] == pytest.approx(20_000.0) and asked[2] == pytest.approx(1e6)
    assert {w.msg_id for w in feed.streams.wanted} <= set(asked)
    # It heard a ground station: MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, our ids.
    assert v.gcs_heartbeats and set(v.gcs_heartbeats) == {(*OWN, 6, 8)}
    s = feed.summary()
    assert s["streams"]["results"]["ATTITUDE"] == "accepted"
    assert s["streams"]["results"]["HIL_STATE_QUATERNION"] == "denied"
    assert s["streams"]["data_streams"] == {} and s["streams"]["rounds"] == 1
    assert s["can_send"] and s["link"] is None and s["link_drops"] == 0
    assert s["heard"]["1:1"]["COMMAND_ACK"] == len(v.asked)
    assert feed.silence_note() is None and s["silence_notes"] == []
    json.dumps(s)


def test_a_vehicle_without_set_message_interval_streams_after_request_data_stream(
    udp: tuple[MavlinkFeed, Callable[..., Autopilot]], clock: Clock
) -> None:
    feed, make = udp
    v = make(answer=UNSUPPORTED)
    assert run(feed, clock, v, lambda: feed.ok)
    assert v.asked[0][0] == ATTITUDE_ID and len(v.asked) == 1  # the rest go to data streams
    assert v.data_streams[EXTRA1] == 50
    assert feed.summary()["streams"]["data_streams"]["EXTRA1"] == 50


def test_a_heartbeat_only_vehicle_is_named_once(
    udp: tuple[MavlinkFeed, Callable[..., Autopilot]], clock: Clock
) -> None:
    feed, make = udp
    v = make(answer=None, stream=False)  # hears nothing we ask, sends heartbeats only
    assert run(feed, clock, v, lambda: feed.silence_note() is not None)
    note = feed.silence_note()
    assert note is not None and "\n" not in note
    assert note.startswith("feed: vehicle 1:1 sends HEARTBEAT only for 3.0 s; "
                           "asked SET_MESSAGE_INTERVAL for ATTITUDE,")
    assert "(acks: all no ack)" in note
    assert "REQUEST_DATA_STREAM EXTRA1 at 50 Hz" in note
    # Sent at 0, 1, 2 and 3 s; the last in the same round as the note, if delivered by then.
    assert note.endswith(("; came: HEARTBEAT 4", "; came: HEARTBEAT 3")), note
    run(feed, clock, v, lambda: False, rounds=300)  # 6 s more of the same
    assert feed.notes == [note] and not feed.ok
    events = [e["event"] for e in feed.summary()["events"]]
    assert note.removeprefix("feed: ") in events
    assert v.asked and all(m == ATTITUDE_ID for m, _ in v.asked)  # tried, then gave up


def test_no_heartbeat_at_all_is_named_and_nothing_is_asked(clock: Clock) -> None:
    with MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), clock=clock) as feed:
        assert not feed.can_send  # a udpin that has heard no peer sends nowhere
        assert run(feed, clock, None, lambda: feed.silence_note() is not None)
        note = feed.silence_note()
        assert note == ("feed: no vehicle heartbeat on udpin:127.0.0.1:0 for 3.0 s; "
                        "no peer has sent a packet; heard: nothing")
        assert feed.streams.commands_sent == 0


def test_a_vehicle_rebooting_over_udp_is_asked_again(
    udp: tuple[MavlinkFeed, Callable[..., Autopilot]], clock: Clock
) -> None:
    feed, make = udp
    # Boot time: PX4-like, ATTITUDE at 5 Hz unasked; after the reboot it counts from zero.
    v = make(default_attitude_hz=5.0)
    assert run(feed, clock, v, lambda: feed.ok and feed.streams.settled)
    first = len(v.asked)
    assert run(feed, clock, v, lambda: v.boot_ms > 5_000)
    v.reboot()
    assert run(feed, clock, v, lambda: feed.streams.rounds == 2 and feed.streams.settled)
    assert "rebooted" in feed.streams.reasks[-1][1] and len(v.asked) == 2 * first
    assert run(feed, clock, v, lambda: feed.ok)
    # Heartbeat gap: silent longer than vehicle_timeout_s, then back.
    v.heartbeats_on = False
    v.default_attitude_hz, v.stream = 0.0, False
    assert run(feed, clock, v, lambda: False, rounds=150) is False
    v.reboot()
    v.heartbeats_on, v.stream = True, True
    assert run(feed, clock, v, lambda: feed.streams.rounds >= 3 and feed.ok)
    assert "without a heartbeat" in feed.streams.reasks[1][1]
    assert [r["why"] for r in feed.summary()["streams"]["reasks"]] == [
        why for _, why in feed.streams.reasks]


def test_no_stream_request_asks_nothing_and_heartbeats_as_an_onboard_controller(
    clock: Clock,
) -> None:
    config = MavlinkConfig(stream_request=False)
    with MavlinkFeed("udpin:127.0.0.1:0", config, clock=clock) as feed:
        addr = feed.local_address
        assert addr is not None
        v = Autopilot(f"udpout:127.0.0.1:{addr[1]}", default_attitude_hz=50.0)
        try:
            assert run(feed, clock, v, lambda: feed.ok and len(v.gcs_heartbeats) >= 2)
            assert v.asked == [] and v.data_streams == {}
            assert {h[2] for h in v.gcs_heartbeats} == {18}
            assert feed.summary()["streams"]["asked"] == "asked nothing (stream requests off)"
        finally:
            v.close()


def test_requests_are_signed_with_the_feed_key(clock: Clock) -> None:
    key = bytes(range(32))
    with MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), signing_key=key,
                     clock=clock) as feed:
        addr = feed.local_address
        assert addr is not None
        v = Autopilot(f"udpout:127.0.0.1:{addr[1]}")
        v.mav.signing.secret_key = key  # the feed drops what is unsigned
        v.mav.signing.sign_outgoing = True
        v.mav.signing.timestamp = wall_ticks(time.time())
        checker = SignatureChecker(key, time.time)
        try:
            assert run(feed, clock, v, lambda: feed.ok and feed.streams.settled)
        finally:
            v.close()
        assert len(v.command_packets) == len(feed.streams.wanted)
        assert all(checker.check(p) is None for p in v.command_packets)


def test_follow_takes_no_stream_request() -> None:
    from hil.cli import build_parser

    args = build_parser().parse_args(["follow", "udpin:127.0.0.1:14550", "--no-stream-request"])
    assert args.no_stream_request is True
    assert build_parser().parse_args(["follow"]).no_stream_request is False


# --- TCP: the server closes, refuses, comes back ---------------------------------------------


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_tcp_reconnects_after_the_server_restarts_and_asks_again(clock: Clock) -> None:
    v = Autopilot("tcpin:127.0.0.1:0")
    port = v.port
    feed = MavlinkFeed(f"tcp:127.0.0.1:{port}", MavlinkConfig(), clock=clock)
    try:
        assert run(feed, clock, v, lambda: feed.ok and feed.streams.settled)
        first = len(v.asked)
        assert first == len(feed.streams.wanted)
        assert all(h[2] == 6 for h in v.gcs_heartbeats)
        # The simulator restarts: its server closes; while it is down, connects are refused.
        v.close()
        assert run(feed, clock, None, lambda: feed.summary()["link"]["failed_attempts"] >= 2)
        assert feed.link_drops == 1 and not feed.can_send
        v = Autopilot(f"tcpin:127.0.0.1:{port}")
        assert run(feed, clock, v, lambda: feed.reconnects == 1 and feed.ok
                   and feed.streams.settled)
        assert len(v.asked) == first  # the new process was asked afresh
        s = feed.summary()
        assert s["link_drops"] == 1 and s["reconnects"] == 1 and s["link"]["state"] == "connected"
        assert s["streams"]["rounds"] == 2 and s["streams"]["reasks"][-1]["why"] == "link back"
        events = [e["event"] for e in s["events"]]
        assert "link back" in events and any(e.startswith("link dropped") for e in events)
    finally:
        feed.close()
        v.close()


def test_tcp_with_nothing_listening_never_blocks_and_is_named(clock: Clock) -> None:
    port = free_tcp_port()
    with MavlinkFeed(f"tcp:127.0.0.1:{port}", MavlinkConfig(), clock=clock) as feed:
        assert run(feed, clock, None, lambda: feed.silence_note() is not None)
        note = feed.silence_note()
        assert note is not None
        assert note.startswith(f"feed: no vehicle heartbeat on tcp:127.0.0.1:{port} for 3.0 s; "
                               "link not connected: Connection refused (")
        assert note.endswith("heard: nothing")
        assert feed.heartbeats_sent == 0 and feed.streams.commands_sent == 0
        # Backoff: 0.25 s doubling to 2 s over 3 s of polls, not a try per poll.
        assert 3 <= feed.summary()["link"]["attempts"] <= 6


def test_tcp_link_refuses_a_name_that_does_not_resolve() -> None:
    with pytest.raises(InputError):
        TcpLink("no-such-host.invalid", 5760, min_backoff_s=0.1, max_backoff_s=1.0)


# --- the command ---------------------------------------------------------------------------------


def test_follow_prints_the_silence_note_and_the_streams_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hil.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cfg = tmp_path / "fast.toml"
    # Longer than the wait for the vehicle's next 1 Hz heartbeat once the socket is bound.
    cfg.write_text("[mavlink]\nsilent_after_s = 1.5\n")
    halt = threading.Event()

    def heartbeats_only() -> None:
        v = Autopilot(f"udpout:127.0.0.1:{port}", answer=None, stream=False)
        try:
            while not halt.is_set():
                v.step()
                time.sleep(DT)
        finally:
            v.close()

    thread = threading.Thread(target=heartbeats_only, daemon=True)
    thread.start()
    try:
        code = main(["--config", str(cfg), "follow", f"udpin:127.0.0.1:{port}", "--backend",
                     "mirror", "--duration", "3", "--quiet", "--out", str(tmp_path / "out")])
    finally:
        halt.set()
        thread.join(timeout=5)
    assert code == 0
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.startswith("feed: ")]
    assert len(lines) == 1 and lines[0].startswith("feed: vehicle 1:1 sends HEARTBEAT only")
    assert "streams" in captured.out and "asked SET_MESSAGE_INTERVAL" in captured.out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["feed"]["silence_notes"] == [lines[0]]
