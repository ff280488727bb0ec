"""The feed over real UDP sockets on 127.0.0.1, with a pymavlink sender on the other end."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hil.errors import InputError
from hil.mavlink.coords import (
    G0_M_S2,
    euler_to_quaternion,
    gravity_specific_force,
    specific_force_from_velocity,
)
from hil.mavlink.decode import VehicleSample
from hil.mavlink.feed import FORCE_PRIORITY, MavlinkFeed, parse_connection, parse_source
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.sender import MotionSender
from hil.mavlink.signing import SignatureChecker, load_signing_key

KEY = bytes(range(32))
LEVEL = (0.0, 0.0, 0.0)


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def open_pair(clock: Callable[[], float], *, source: tuple[int, int | None] | None = None,
              key: bytes | None = None, sender_key: bytes | None = None,
              system_id: int = 1,
              config: MavlinkConfig | None = None) -> tuple[MavlinkFeed, MotionSender]:
    feed = MavlinkFeed("udpin:127.0.0.1:0", config or MavlinkConfig(), source=source,
                       signing_key=key, clock=clock)
    addr = feed.local_address
    assert addr is not None and addr[0] == "127.0.0.1"
    sender = MotionSender(f"udpout:127.0.0.1:{addr[1]}", system_id=system_id,
                          signing_key=sender_key)
    return feed, sender


@pytest.fixture
def pair(clock: FakeClock) -> Iterator[tuple[MavlinkFeed, MotionSender]]:
    feed, sender = open_pair(clock)
    yield feed, sender
    sender.close()
    feed.close()


def pump(feed: MavlinkFeed, until: Callable[[], bool], timeout: float = 2.0) -> list[VehicleSample]:
    """Poll until ``until()`` (loopback delivery is fast but not instantaneous)."""
    samples: list[VehicleSample] = []
    end = time.monotonic() + timeout
    while True:
        s = feed.poll()
        if s is not None:
            samples.append(s)
        if until() or time.monotonic() > end:
            return samples
        time.sleep(0.002)


def accepted(feed: MavlinkFeed, kind: str = "ATTITUDE") -> int:
    return feed.accepted.get(kind, 0)


def send_attitude(sender: MotionSender, t: float, roll: float = 0.05, **kw: object) -> None:
    sender.send(sender.attitude(t, (roll, 0.0, 0.0), LEVEL), **kw)


def test_locks_onto_the_first_heartbeating_vehicle(pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    send_attitude(sender, 1.0)
    pump(feed, lambda: feed.drops["before_lock"] == 1)
    assert feed.drops["before_lock"] == 1 and feed.source is None
    # A ground station is not a vehicle.
    sender.send(sender.mav.heartbeat_encode(6, 8, 0, 0, 4), system_id=200)
    sender.heartbeat(system_id=3)
    pump(feed, lambda: feed.source is not None)
    assert feed.source == (3, 1)
    send_attitude(sender, 1.1, system_id=3)
    send_attitude(sender, 1.2, roll=0.9, system_id=7)
    samples = pump(feed, lambda: feed.drops["other_source"] == 1)
    pump(feed, lambda: accepted(feed) == 1)
    assert accepted(feed) == 1 and feed.drops["other_source"] == 1
    assert all(s.attitude_rad[0] == pytest.approx(0.05) for s in samples)
    assert feed.summary()["source"] == [3, 1]


def test_source_system_given_locks_its_heartbeating_component(clock: FakeClock) -> None:
    feed, sender = open_pair(clock, source=(7, None))
    with feed, sender:
        sender.heartbeat(system_id=3)
        sender.heartbeat(system_id=7)
        pump(feed, lambda: feed.source is not None)
        assert feed.source == (7, 1)


def test_source_system_and_component_needs_no_heartbeat(clock: FakeClock) -> None:
    feed, sender = open_pair(clock, source=(4, 1), system_id=4)
    with feed, sender:
        send_attitude(sender, 1.0)
        pump(feed, lambda: accepted(feed) == 1)
        assert accepted(feed) == 1 and feed.ok
        sender.mav.srcComponent = 2
        send_attitude(sender, 1.1)
        pump(feed, lambda: feed.drops["other_source"] == 1)
        assert feed.drops["other_source"] == 1


def test_signing_drops_unsigned_wrongly_signed_and_replayed(clock: FakeClock) -> None:
    feed, sender = open_pair(clock, key=KEY, sender_key=KEY)
    with feed, sender:
        assert feed.signing
        sender.heartbeat()
        pump(feed, lambda: feed.source is not None)
        send_attitude(sender, 1.0)
        pump(feed, lambda: accepted(feed) == 1)
        send_attitude(sender, 1.1, roll=0.9, signed=False)
        send_attitude(sender, 1.2, roll=0.9, key=bytes(32))
        # A forged packet with a far-future timestamp must not lock out the genuine stream.
        forged = sender.mav.signing.timestamp
        sender.mav.signing.timestamp = forged + 10**12
        send_attitude(sender, 1.3, roll=0.9, key=b"\x01" * 32)
        sender.mav.signing.timestamp = forged
        good = sender.pack(sender.attitude(1.4, (0.05, 0.0, 0.0), LEVEL))
        sender.send_raw(good)
        sender.send_raw(good)  # a replay
        samples = pump(feed, lambda: feed.drops["stale_signature"] == 1 and accepted(feed) == 2)
        assert feed.drops["unsigned"] == 1
        assert feed.drops["bad_signature"] == 2
        assert feed.drops["stale_signature"] == 1
        assert accepted(feed) == 2
        assert all(abs(s.attitude_rad[0]) < 0.1 for s in samples)


def test_signing_on_and_an_unsigned_sender_locks_nothing(clock: FakeClock) -> None:
    feed, sender = open_pair(clock, key=KEY)
    with feed, sender:
        sender.heartbeat()
        send_attitude(sender, 1.0)
        pump(feed, lambda: feed.drops["unsigned"] == 2)
        assert feed.drops["unsigned"] == 2 and feed.source is None and not feed.ok


def test_bad_input_is_dropped_by_reason_and_never_reaches_a_sample(
    pair: tuple[MavlinkFeed, MotionSender],
) -> None:
    feed, sender = pair
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    rng = random.Random(5)
    faults = {
        "garbage": "garbage",
        "crc": "crc",
        "nan": "nan",
        "absurd_attitude": "absurd_attitude",
        "absurd_accel": "absurd_accel",
        "time_backwards": "time_backwards",
        "other_system": "other_source",
    }
    samples: list[VehicleSample] = []
    rounds = 5
    for k in range(rounds):
        t = 10.0 + k
        sender.send_state(t, _state())
        for fault in faults:
            sender.send_fault(fault, t, rng)
        want = k + 1
        samples += pump(feed, lambda want=want: all(
            feed.drops[r] >= want for r in faults.values()))
    for reason in faults.values():
        assert feed.drops[reason] == rounds, (reason, feed.drops)
    assert accepted(feed) == rounds and accepted(feed, "HIGHRES_IMU") == rounds
    assert samples
    for s in samples:
        assert all(math.isfinite(v) for v in (*s.attitude_rad, *s.specific_force_m_s2))
        assert abs(s.attitude_rad[0]) < 0.1  # the other system's 0.3 rad never got in
        assert s.specific_force_m_s2 == pytest.approx((0.1, 0.0, -G0_M_S2), abs=1e-5)
    summary = feed.summary()
    assert summary["drops_total"] == rounds * len(faults)


def _state() -> object:
    from hil.mavlink.sender import MotionState

    return MotionState((0.02, 0.0, 0.0), LEVEL, (0.1, 0.0, -G0_M_S2), (0.0, 0.0, 0.0))


def test_a_truncated_packet_does_not_eat_the_next_datagram(
    pair: tuple[MavlinkFeed, MotionSender],
) -> None:
    feed, sender = pair
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    # Junk ending in what looks like the start of a MAVLink 2 packet.
    sender.send_raw(b"\x00\x11\x22\xfd\x1c\x00")
    send_attitude(sender, 1.0)
    pump(feed, lambda: accepted(feed) == 1)
    assert accepted(feed) == 1
    assert feed.drops["garbage"] >= 1


def test_poll_drains_to_the_newest_sample(pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    for k in range(200):
        send_attitude(sender, 1.0 + k * 0.01, roll=k * 0.001)
    time.sleep(0.1)
    s = feed.poll()
    assert s is not None and s.attitude_rad[0] == pytest.approx(0.199, abs=1e-6)
    # Only the source's newest max_decode_per_kind were decoded: the rest superseded unread.
    keep = feed.config.max_decode_per_kind
    assert accepted(feed) == keep and feed.superseded == 200 - keep
    assert feed.poll() is None  # nothing new


def test_a_flood_keeps_its_heartbeat_and_decodes_only_the_newest(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    # Not locked yet: the one HEARTBEAT is older than the newest of everything, and kept.
    feed, sender = pair
    sender.heartbeat()
    for k in range(200):  # (the socket's default buffer holds about 250 such datagrams)
        send_attitude(sender, 1.0 + k * 0.01, roll=k * 0.001)
    time.sleep(0.1)
    s = feed.poll()
    keep = feed.config.max_decode_per_kind
    assert feed.source == (1, 1)
    assert s is not None and s.attitude_rad[0] == pytest.approx(0.199, abs=1e-6)
    assert accepted(feed) == keep and feed.superseded == 200 - keep
    assert feed.summary()["superseded"] == 200 - keep and feed.summary()["drops_total"] == 0


def test_a_flood_of_junk_never_pushes_the_vehicle_out(pair: tuple[MavlinkFeed, MotionSender]) -> None:
    # Locked: 220 junk datagrams around one real sample, in one poll. The junk competes
    # for the poll's decodes; the vehicle's own sample is decoded whatever the junk.
    feed, sender = pair
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = feed.local_address
        assert addr is not None
        for k in range(221):
            if k == 110:
                send_attitude(sender, 2.0, roll=0.25)
            else:
                junk.sendto(b"\x00" * 20, ("127.0.0.1", addr[1]))
        time.sleep(0.1)
        s = feed.poll()
    finally:
        junk.close()
    assert s is not None and s.attitude_rad[0] == pytest.approx(0.25, abs=1e-6)
    assert accepted(feed) == 1
    total = feed.config.max_decode_per_poll
    # One kind of junk: only its newest max_decode_per_kind were decoded (as garbage).
    assert feed.drops["garbage"] == min(feed.config.max_decode_per_kind, total - 1)
    assert feed.superseded == 220 - feed.drops["garbage"]


def test_datagrams_the_decode_cap_leaves_out_are_counted_superseded(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    # The per-poll cap (not the per-kind one) leaves junk undecoded: each one is counted.
    feed, sender = pair
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    feed.config = dataclasses.replace(feed.config, max_decode_per_poll=8)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = feed.local_address
        assert addr is not None
        for _ in range(30):
            junk.sendto(b"\x00" * 20, ("127.0.0.1", addr[1]))
        send_attitude(sender, 2.0, roll=0.25)
        time.sleep(0.1)
        s = feed.poll()
    finally:
        junk.close()
    assert s is not None and s.attitude_rad[0] == pytest.approx(0.25, abs=1e-6)
    assert feed.drops["garbage"] == 7  # the vehicle's sample, then 7 of the junk
    assert feed.superseded == 30 - 7 and feed.summary()["superseded"] == 23


def test_loss_and_recovery_and_a_sender_restart(
    pair: tuple[MavlinkFeed, MotionSender], clock: FakeClock
) -> None:
    feed, sender = pair
    sender.heartbeat()
    send_attitude(sender, 50.0)
    pump(feed, lambda: feed.ok)
    assert feed.ok and not feed.lost and feed.events[-1][1] == "started"
    clock.t += 0.4
    assert feed.poll() is None and feed.ok
    clock.t += 0.2  # 0.6 s without a sample: beyond loss_timeout_s = 0.5
    feed.poll()
    assert feed.lost and feed.loss_events == 1
    # The vehicle restarted: its boot time counts from zero again, and that is fine.
    send_attitude(sender, 0.5)
    pump(feed, lambda: feed.ok)
    assert feed.ok and feed.recoveries == 1 and feed.drops["time_backwards"] == 0
    # While running, going backwards is refused.
    send_attitude(sender, 0.2)
    pump(feed, lambda: feed.drops["time_backwards"] == 1)
    assert feed.drops["time_backwards"] == 1
    events = [e["event"] for e in feed.summary()["events"]]
    assert events == ["locked 1:1", "started", "lost", "recovered"]
    assert feed.summary()["loss_events"] == 1 and feed.summary()["recoveries"] == 1


def test_force_sources_fall_back_in_order(pair: tuple[MavlinkFeed, MotionSender],
                                          clock: FakeClock) -> None:
    feed, sender = pair
    sender.heartbeat()
    att = (0.1, 0.05, 0.0)
    sender.send(sender.attitude(1.0, att, LEVEL))
    (s,) = pump(feed, lambda: accepted(feed) == 1)[-1:]
    assert s.force_source == "gravity"
    assert s.specific_force_m_s2 == pytest.approx(gravity_specific_force(s.attitude_rad))
    # Two LOCAL_POSITION_NED 0.1 s apart, accelerating north at 1 m/s².
    sender.send(sender.mav.local_position_ned_encode(1000, 0, 0, 0, 10.0, 0, 0))
    sender.send(sender.mav.local_position_ned_encode(1100, 1, 0, 0, 10.1, 0, 0))
    sender.send(sender.attitude(1.1, att, LEVEL))
    s = pump(feed, lambda: accepted(feed) == 2)[-1]
    assert s.force_source == "LOCAL_POSITION_NED" and s.velocity_ned_m_s is not None
    sender.send(sender.mav.scaled_imu_encode(1200, 0, 0, -1000, 0, 0, 0, 0, 0, 0))
    sender.send(sender.attitude(1.2, att, LEVEL))
    s = pump(feed, lambda: accepted(feed) == 3)[-1]
    assert s.force_source == "SCALED_IMU"
    assert s.specific_force_m_s2 == pytest.approx((0.0, 0.0, -G0_M_S2))
    sender.send(sender.highres_imu(1.3, (0.2, 0.0, -9.7), LEVEL))
    sender.send(sender.attitude(1.3, att, LEVEL))
    s = pump(feed, lambda: accepted(feed) == 4)[-1]
    assert s.force_source == "HIGHRES_IMU"
    # A stale IMU (older than loss_timeout_s) gives way to the next source.
    clock.t += 0.45
    sender.send(sender.attitude(1.8, att, LEVEL))
    pump(feed, lambda: accepted(feed) == 5)
    clock.t += 0.1
    sender.send(sender.attitude(1.9, att, LEVEL))
    s = pump(feed, lambda: accepted(feed) == 6)[-1]
    assert s.force_source == "gravity"


# Asking for streams it is a ground station (autopilots stream to a GCS they see);
# told to stay silent, an onboard controller as before.
@pytest.mark.parametrize(("ask", "mav_type"), [(True, 6), (False, 18)])
def test_the_bridge_heartbeats_at_1_hz_signed_as_gcs_or_onboard_controller(ask: bool,
                                                                           mav_type: int) -> None:
    feed, sender = open_pair(time.monotonic, key=KEY, sender_key=KEY,
                             config=MavlinkConfig(stream_request=ask))
    checker = SignatureChecker(KEY, time.time)
    with feed, sender:
        sender.heartbeat()
        beats: list[tuple[float, object]] = []
        end = time.monotonic() + 3.3
        while time.monotonic() < end:
            feed.poll()
            beats += [(time.monotonic(), m) for m in sender.receive()
                      if m.get_type() == "HEARTBEAT"]
            time.sleep(0.01)
        assert 3 <= len(beats) <= 4, len(beats)
        gaps = [b[0] - a[0] for a, b in itertools.pairwise(beats)]
        assert all(0.9 <= g <= 1.1 for g in gaps), gaps
        for _, m in beats:
            raw = bytes(m.get_msgbuf())  # type: ignore[attr-defined]
            assert raw[0] == 0xFD  # MAVLink 2
            assert checker.check(raw) is None
            assert (m.get_srcSystem(), m.get_srcComponent()) == (250, 191)  # type: ignore[attr-defined]
            assert m.autopilot == 8 and m.type == mav_type  # type: ignore[attr-defined]
        assert feed.heartbeats_sent == len(beats)


def test_connection_strings_sources_and_keys(tmp_path: Path) -> None:
    assert parse_connection("udpin:127.0.0.1:14550") == ("udpin:127.0.0.1:14550", None)
    assert parse_connection("tcp:127.0.0.1:5760") == ("tcp:127.0.0.1:5760", None)
    assert parse_connection("/dev/ttyUSB0,921600") == ("/dev/ttyUSB0", 921600)
    assert parse_connection("udpout:localhost:14550") == ("udpout:localhost:14550", None)
    for bad in ("", "udpin:14550", "udpin:127.0.0.1:port", "udpin:127.0.0.1:70000",
                "flight.tlog", "/dev/ttyUSB0,fast", "udpout:256.1.1.1:14550",
                "udpout:127.0.0.1.5:14550", "tcp:1.2.3:5760"):
        with pytest.raises(InputError):
            parse_connection(bad)
    assert parse_source("1") == (1, None)
    assert parse_source("1:191") == (1, 191)
    for bad in ("0", "256", "1:0", "a:b", ""):
        with pytest.raises(InputError):
            parse_source(bad)
    hexfile = tmp_path / "key.hex"
    hexfile.write_text(KEY.hex() + "\n")
    raw = tmp_path / "key.bin"
    raw.write_bytes(KEY)
    assert load_signing_key(hexfile) == KEY == load_signing_key(raw)
    short = tmp_path / "short"
    short.write_text("abcd")
    for bad_path in (short, tmp_path / "missing"):
        with pytest.raises(InputError):
            load_signing_key(bad_path)
    with pytest.raises(InputError):
        MavlinkFeed("nowhere", MavlinkConfig(), clock=time.monotonic)


def test_close_is_idempotent_and_a_closed_feed_refuses_to_poll(clock: FakeClock) -> None:
    feed = MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), clock=clock)
    addr = feed.local_address
    assert addr is not None
    feed.close()
    feed.close()
    with pytest.raises(InputError):
        feed.poll()


# --- the autopilots' other message sets: priorities, fallback attitude, landed state -------


def accepted_reaches(feed: MavlinkFeed, n: int, kind: str = "ATTITUDE") -> Callable[[], bool]:
    return lambda: accepted(feed, kind) == n


def lock(feed: MavlinkFeed, sender: MotionSender) -> None:
    sender.heartbeat()
    pump(feed, lambda: feed.source is not None)
    assert feed.source is not None


def hil_state(sender: MotionSender, t_s: float, att: tuple[float, float, float] = LEVEL,
              v_cm_s: tuple[int, int, int] = (0, 0, 0),
              rates: tuple[float, float, float] = LEVEL) -> None:
    # xacc..zacc 0, as PX4 sends them in a hover (NED m/s², truncated): never read.
    sender.send(sender.mav.hil_state_quaternion_encode(
        round(t_s * 1e6), list(euler_to_quaternion(*att)), *rates, 473_977_000, 85_455_000,
        488_000, *v_cm_s, 0, 0, 0, 0, 0))


def ahrs2(sender: MotionSender, att: tuple[float, float, float]) -> None:
    sender.send(sender.mav.ahrs2_encode(*att, 100.0, 473_977_000, 85_455_000))


def send_force(sender: MotionSender, name: str, fx_g: float, t_s: float) -> None:
    """Source ``name`` saying: level, specific force (fx_g·g, 0, −g), at vehicle time t_s."""
    mav, ms, fx = sender.mav, round(t_s * 1000), fx_g * G0_M_S2
    mg = round(fx_g * 1000)
    if name == "HIGHRES_IMU":
        sender.send(mav.highres_imu_encode(ms * 1000, fx, 0, -G0_M_S2, *[0] * 10, 0x3F))
    elif name in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"):
        sender.send(getattr(mav, name.lower() + "_encode")(ms, mg, 0, -1000, *[0] * 6))
    elif name == "RAW_IMU":
        sender.send(mav.raw_imu_encode(ms * 1000, mg, 0, -1000, *[0] * 6))
    elif name == "SIM_STATE":
        sender.send(mav.sim_state_encode(1, 0, 0, 0, 0, 0, 0, fx, 0, -G0_M_S2, 0, 0, 0,
                                         47.0, 8.0, 500.0, 1.0, 1.0, 0, 0, 0))
    else:  # a velocity accelerating north at fx over 0.1 s, differentiated by the feed
        for dt, v in ((0.0, 10.0), (0.1, 10.0 + fx * 0.1)):
            if name == "HIL_STATE_QUATERNION":
                hil_state(sender, t_s + dt, v_cm_s=(round(v * 100), 0, 0))
            else:
                sender.send(mav.local_position_ned_encode(round((t_s + dt) * 1000), 0, 0, 0,
                                                          v, 0, 0))


def test_specific_force_sources_rank_in_the_stated_order(
        pair: tuple[MavlinkFeed, MotionSender], clock: FakeClock) -> None:
    feed, sender = pair
    lock(feed, sender)
    assert FORCE_PRIORITY == ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3",
                              "SIM_STATE", "HIL_STATE_QUATERNION", "RAW_IMU",
                              "LOCAL_POSITION_NED")
    # Round k: every source from the k-th on says its own force, all at once; the
    # k-th must win. (Between rounds the clock moves past loss_timeout_s: the last
    # round's sources go stale.)
    for k, name in enumerate(FORCE_PRIORITY):
        clock.t += 0.6
        t = 10.0 * (k + 1)
        send_attitude(sender, t, roll=0.0)
        for j, other in enumerate(FORCE_PRIORITY[k:], start=k):
            send_force(sender, other, 0.1 * (j + 1), t)
        send_attitude(sender, t + 0.2, roll=0.0)
        s = pump(feed, accepted_reaches(feed, 2 * (k + 1)))[-1]
        assert s.force_source == name, (k, s.force_source)
        assert s.specific_force_m_s2 == pytest.approx((0.1 * (k + 1) * G0_M_S2, 0, -G0_M_S2),
                                                      abs=0.05)
    clock.t += 0.6
    send_attitude(sender, 100.0, roll=0.0)
    s = pump(feed, lambda: accepted(feed) == 2 * len(FORCE_PRIORITY) + 1)[-1]
    assert s.force_source == "gravity"
    summary = feed.summary()
    assert summary["force_source"] == "gravity" and summary["attitude_source"] == "ATTITUDE"
    assert set(summary["force_sources_seen"]) == {*FORCE_PRIORITY, "gravity"}
    assert feed.drops == dict.fromkeys(feed.drops, 0)


def test_scaled_imu2_beats_raw_imu_and_raw_imu_stands_in(
        pair: tuple[MavlinkFeed, MotionSender], clock: FakeClock) -> None:
    # ArduPilot's RAW_SENSORS group: RAW_IMU (its IMU 0) and SCALED_IMU2 (IMU 1).
    feed, sender = pair
    lock(feed, sender)
    sender.send(sender.mav.raw_imu_encode(1_000_000, 0, 0, -2000, 0, 0, 0, 0, 0, 0))
    sender.send(sender.mav.scaled_imu2_encode(1000, 100, 0, -1000, 0, 0, 0, 0, 0, 0))
    send_attitude(sender, 1.0, roll=0.0)
    s = pump(feed, lambda: accepted(feed) == 1)[-1]
    assert s.force_source == "SCALED_IMU2"
    assert s.specific_force_m_s2 == pytest.approx((0.1 * G0_M_S2, 0.0, -G0_M_S2))
    clock.t += 0.3  # SCALED_IMU2 still fresh: still the source
    sender.send(sender.mav.raw_imu_encode(1_300_000, 0, 0, -2000, 0, 0, 0, 0, 0, 0))
    send_attitude(sender, 1.3, roll=0.0)
    assert pump(feed, lambda: accepted(feed) == 2)[-1].force_source == "SCALED_IMU2"
    clock.t += 0.3  # 0.6 s since SCALED_IMU2: stale; RAW_IMU stands in
    sender.send(sender.mav.raw_imu_encode(1_600_000, 0, 0, -2000, 0, 0, 0, 0, 0, 0))
    send_attitude(sender, 1.6, roll=0.0)
    s = pump(feed, lambda: accepted(feed) == 3)[-1]
    assert s.force_source == "RAW_IMU"
    assert s.specific_force_m_s2 == pytest.approx((0.0, 0.0, -2 * G0_M_S2))
    assert feed.summary()["force_sources_seen"] == {"SCALED_IMU2": 2, "RAW_IMU": 1}
    assert accepted(feed, "RAW_IMU") == 3 and accepted(feed, "SCALED_IMU2") == 1


def test_hil_state_quaternion_alone_gives_attitude_rates_and_force(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    lock(feed, sender)
    att = (0.1, 0.05, 1.0)
    hil_state(sender, 1.0, att, (1000, 0, 0), (0.01, 0.02, 0.03))
    s = pump(feed, lambda: accepted(feed, "HIL_STATE_QUATERNION") == 1)[-1]
    assert s.attitude_source == "HIL_STATE_QUATERNION"
    assert s.attitude_rad == pytest.approx(att, abs=1e-6)
    assert s.rates_rad_s == pytest.approx((0.01, 0.02, 0.03), abs=1e-7)
    # One velocity is no difference yet; its xacc..zacc of 0 are not a free fall.
    assert s.force_source == "gravity"
    assert s.specific_force_m_s2 == pytest.approx(gravity_specific_force(s.attitude_rad))
    hil_state(sender, 1.1, att, (1020, 0, 0))  # 2 m/s² north
    s = pump(feed, lambda: accepted(feed, "HIL_STATE_QUATERNION") == 2)[-1]
    assert s.force_source == "HIL_STATE_QUATERNION"
    assert s.specific_force_m_s2 == pytest.approx(specific_force_from_velocity(
        s.attitude_rad, (10.0, 0, 0), (10.2, 0, 0), 0.1), abs=1e-6)
    assert s.velocity_ned_m_s == pytest.approx((10.2, 0.0, 0.0))
    # 10 ms later is too close to difference (cm/s over 10 ms is 1 m/s² of rounding): the
    # reference stays, and 20 ms after it the difference is taken from it.
    hil_state(sender, 1.11, att, (1030, 0, 0))
    hil_state(sender, 1.12, att, (1026, 0, 0))  # 3 m/s² north since 1.1 s
    s = pump(feed, lambda: accepted(feed, "HIL_STATE_QUATERNION") == 4)[-1]
    assert s.specific_force_m_s2 == pytest.approx(specific_force_from_velocity(
        s.attitude_rad, (10.2, 0, 0), (10.26, 0, 0), 0.02), abs=1e-4)
    summary = feed.summary()
    assert summary["attitude_source"] == "HIL_STATE_QUATERNION"
    assert set(summary["attitude_sources_seen"]) == {"HIL_STATE_QUATERNION"}


def test_ahrs2_alone_takes_its_rates_from_a_fresh_imu_gyro(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    lock(feed, sender)
    sender.send(sender.mav.scaled_imu2_encode(1000, 0, 0, -1000, 100, -50, 200, 0, 0, 0))
    ahrs2(sender, (0.2, -0.1, 0.5))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 1)[-1]
    assert s.attitude_source == "AHRS2"
    assert s.attitude_rad == pytest.approx((0.2, -0.1, 0.5), abs=1e-6)
    assert s.rates_rad_s == pytest.approx((0.1, -0.05, 0.2))
    assert s.force_source == "SCALED_IMU2"
    summary = feed.summary()
    assert summary["rates_source"] == "SCALED_IMU2" and summary["attitude_source"] == "AHRS2"


def test_ahrs2_without_an_imu_differences_its_attitudes(
        pair: tuple[MavlinkFeed, MotionSender], clock: FakeClock) -> None:
    feed, sender = pair
    lock(feed, sender)
    ahrs2(sender, (0.0, 0.0, math.pi - 0.025))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 1)[-1]
    assert s.rates_rad_s == (0.0, 0.0, 0.0) and feed.rates_source == "none"
    assert s.force_source == "gravity"
    clock.t += 0.1
    ahrs2(sender, (0.0, 0.0, -math.pi + 0.025))  # yawing right through ±π at 0.5 rad/s
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 2)[-1]
    assert s.rates_rad_s == pytest.approx((0.0, 0.0, 0.5), abs=1e-5)
    assert feed.rates_source == "AHRS2" and s.attitude_source == "AHRS2"
    # A jump no vehicle turns: about 2 rad in 30 ms, over 35 rad/s about one axis.
    clock.t += 0.03
    ahrs2(sender, (2.5, 1.2, 0.0))
    pump(feed, lambda: feed.drops["absurd_rate"] == 1)
    assert feed.drops["absurd_rate"] == 1 and accepted(feed, "AHRS2") == 2
    # The next one differences from where the jump went: no rotation since.
    clock.t += 0.1
    ahrs2(sender, (2.5, 1.2, 0.0))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 3)[-1]
    assert s.attitude_rad == pytest.approx((2.5, 1.2, 0.0), abs=1e-6)
    assert s.rates_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_ahrs2_stands_in_only_while_no_other_attitude_is_fresh(
        pair: tuple[MavlinkFeed, MotionSender], clock: FakeClock) -> None:
    feed, sender = pair
    lock(feed, sender)
    sender.send(sender.attitude(1.0, (0.1, 0.0, 0.0), (0.01, 0.0, 0.0)))
    ahrs2(sender, (0.3, 0.0, 0.0))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 1)[-1]
    assert s.attitude_source == "ATTITUDE" and s.attitude_rad[0] == pytest.approx(0.1)
    clock.t += 0.3  # ATTITUDE 0.3 s old: still fresh
    ahrs2(sender, (0.3, 0.0, 0.0))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 2)[-1]
    assert s.attitude_source == "ATTITUDE" and s.rates_rad_s == pytest.approx((0.01, 0, 0))
    clock.t += 0.3  # 0.6 s: stale; AHRS2 kept the feed alive and now stands in
    ahrs2(sender, (0.3, 0.0, 0.0))
    s = pump(feed, lambda: accepted(feed, "AHRS2") == 3)[-1]
    assert feed.ok and feed.loss_events == 0
    assert s.attitude_source == "AHRS2" and s.attitude_rad[0] == pytest.approx(0.3)
    assert s.rates_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)  # it has not turned
    assert s.specific_force_m_s2 == pytest.approx(gravity_specific_force(s.attitude_rad))
    # The vehicle's attitude is back: it wins again at once.
    sender.send(sender.attitude(1.7, (0.12, 0.0, 0.0), (0.02, 0.0, 0.0)))
    s = pump(feed, lambda: accepted(feed) == 2)[-1]
    assert s.attitude_source == "ATTITUDE" and s.attitude_rad[0] == pytest.approx(0.12)
    seen = feed.summary()["attitude_sources_seen"]
    assert seen["AHRS2"] == 1 and seen["ATTITUDE"] >= 3  # (the first two may share a poll)


def test_landed_state_is_kept_and_put_on_every_sample(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    lock(feed, sender)
    send_attitude(sender, 1.0)
    s = pump(feed, lambda: accepted(feed) == 1)[-1]
    assert s.landed is None and feed.summary()["landed"] is None
    sender.send(sender.mav.extended_sys_state_encode(0, 1))  # on the ground
    # Not motion: it makes no sample of its own.
    assert pump(feed, lambda: accepted(feed, "EXTENDED_SYS_STATE") == 1) == []
    send_attitude(sender, 1.1)
    send_attitude(sender, 1.2)
    samples = pump(feed, lambda: accepted(feed) == 3)
    assert samples and all(s.landed is True for s in samples)
    assert feed.summary()["landed"] is True
    for k, (state, landed) in enumerate([(3, False), (2, False), (4, False), (1, True),
                                         (0, None), (2, False)]):
        sender.send(sender.mav.extended_sys_state_encode(0, state))
        send_attitude(sender, 2.0 + k)
        s = pump(feed, accepted_reaches(feed, 4 + k))[-1]
        assert s.landed is landed, state
    # Another system's landed state is not this vehicle's.
    sender.send(sender.mav.extended_sys_state_encode(0, 1), system_id=9)
    send_attitude(sender, 9.0)
    s = pump(feed, lambda: accepted(feed) == 10)[-1]
    assert s.landed is False and feed.drops["other_source"] == 1


def test_a_hil_state_velocity_jump_is_refused_whole(
        pair: tuple[MavlinkFeed, MotionSender]) -> None:
    feed, sender = pair
    lock(feed, sender)
    hil_state(sender, 1.0, (0.1, 0.0, 0.0))
    pump(feed, lambda: accepted(feed, "HIL_STATE_QUATERNION") == 1)
    # 300 m/s in 0.1 s is 300 g: refused, attitude and all.
    hil_state(sender, 1.1, (0.5, 0.0, 0.0), (30000, 0, 0))
    pump(feed, lambda: feed.drops["absurd_accel"] == 1)
    assert feed.drops["absurd_accel"] == 1 and accepted(feed, "HIL_STATE_QUATERNION") == 1
    send_attitude(sender, 1.2, roll=0.2)
    s = pump(feed, lambda: accepted(feed) == 1)[-1]
    assert s.attitude_rad[0] == pytest.approx(0.2) and s.velocity_ned_m_s == (0.0, 0.0, 0.0)
