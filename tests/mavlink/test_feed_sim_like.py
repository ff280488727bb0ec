"""``feed-sim --like ardupilot|px4``: the vehicle behaves as each autopilot's SITL does.

The behaviour (:class:`VehicleLike`) is pure and checked step by step with time passed
in; the encodings are decoded again by the feed's own decoders; the command runs as a
real process, and a plain pymavlink connection (what a ground station uses) talks to it
over TCP (ArduPilot) or UDP (PX4) on 127.0.0.1. Rates are counted in the vehicle's own
time (``time_boot_ms``), so a stalled test process does not change them; every wait is
bounded.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: our requests in MAVLink 2

import itertools
import json
import math
import re
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.cli import main
from hil.errors import EXIT_USAGE
from hil.mavlink import vehiclelike as vl
from hil.mavlink.coords import G0_M_S2
from hil.mavlink.decode import Reading, decode
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.mavlink.sender import Snapshot, TcpServerLink, encode_vehicle_message
from hil.mavlink.vehiclelike import VehicleLike

CLI = [sys.executable, "-m", "hil.cli", "feed-sim"]
IMUS = {"HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU"}
GCS = mavlink2.MAVLink(None, 255, 190)  # packs the requests a ground station sends
WAIT_S = 30.0  # the longest any single wait may take on a busy host


# --- helpers: requests as they come off the wire ---------------------------------------


def wire(msg: Any) -> Any:
    """``msg`` packed by a ground station (255:190) and parsed back, header and all."""
    parser = mavlink2.MAVLink(None, 1, 1)
    out = parser.parse_buffer(bytearray(msg.pack(GCS)))
    assert out and len(out) == 1
    return out[0]


def set_interval(msg_id: float, interval_us: float, target: int = 1) -> Any:
    return wire(GCS.command_long_encode(target, 1, vl.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                        interval_us, 0, 0, 0, 0, 0))


def command(cmd: int, p1: float = 0.0, p2: float = 0.0) -> Any:
    return wire(GCS.command_long_encode(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0))


def data_stream(stream: int, rate: int, start: int = 1) -> Any:
    return wire(GCS.request_data_stream_encode(1, 1, stream, rate, start))


def run_for(v: VehicleLike, t0: float, t1: float, dt: float = 1e-3) -> Counter[int]:
    """Step ``v`` over [t0, t1) every ``dt``; how many of each message came due."""
    due: Counter[int] = Counter()
    for k in range(round((t1 - t0) / dt)):
        due.update(v.step(t0 + k * dt).due)
    return due


def acks(replies: list[vl.Reply]) -> list[int]:
    return [r.result for r in replies if isinstance(r, vl.Ack)]


# --- the behaviour, pure ------------------------------------------------------------------


def test_ardupilot_sends_nothing_but_heartbeat_until_asked() -> None:
    v = VehicleLike("ardupilot")
    due = run_for(v, 0.0, 10.0)
    assert due == Counter({vl.HEARTBEAT: 10})  # 1 Hz, the first at boot


def test_ardupilot_set_message_interval_as_ardupilot_reads_it() -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    assert acks(v.handle(set_interval(vl.ATTITUDE, 20_000), 0.0)) == [vl.MAV_RESULT_ACCEPTED]
    assert run_for(v, 0.0, 1.0)[vl.ATTITUDE] == 50
    # Whole milliseconds: 30 Hz asked is 33 ms.
    v.handle(set_interval(vl.ATTITUDE, 1e6 / 30), 1.0)
    assert v.interval_s(vl.ATTITUDE) == pytest.approx(0.033)
    # Below 1 ms is 1 ms, and so is any negative other than -1; above a minute, a minute.
    v.handle(set_interval(vl.RAW_IMU, 200), 1.0)
    assert v.interval_s(vl.RAW_IMU) == pytest.approx(0.001)
    v.handle(set_interval(vl.RAW_IMU, -5), 1.0)
    assert v.interval_s(vl.RAW_IMU) == pytest.approx(0.001)
    v.handle(set_interval(vl.RAW_IMU, 1e9), 1.0)
    assert v.interval_s(vl.RAW_IMU) == pytest.approx(60.0)
    # -1 stops it.
    assert acks(v.handle(set_interval(vl.ATTITUDE, -1), 1.0)) == [vl.MAV_RESULT_ACCEPTED]
    assert v.interval_s(vl.ATTITUDE) is None
    # 0 is the group's rate: EXTRA1 at 0 Hz (nothing asked) is off, at 4 Hz 250 ms.
    v.handle(set_interval(vl.ATTITUDE, 0), 1.0)
    assert v.interval_s(vl.ATTITUDE) is None
    v.handle(data_stream(10, 4), 1.0)
    v.handle(set_interval(vl.ATTITUDE, 10_000), 1.0)
    v.handle(set_interval(vl.ATTITUDE, 0), 1.0)
    assert v.interval_s(vl.ATTITUDE) == pytest.approx(0.25)


@pytest.mark.parametrize(("msg_id", "interval_us"), [
    (9999, 20_000),  # no such message
    (24, 20_000),  # GPS_RAW_INT: ArduPilot has it, this vehicle cannot send it
    (vl.EXTENDED_SYS_STATE, 0),  # in no stream group: no default to go back to
    (vl.SIM_STATE, 0),
    (1.5, 20_000),  # not a message id
    (math.nan, 20_000),
])
def test_ardupilot_refuses_what_it_cannot_send_with_failed(msg_id: float,
                                                           interval_us: float) -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    assert acks(v.handle(set_interval(msg_id, interval_us), 0.0)) == [vl.MAV_RESULT_FAILED]
    assert run_for(v, 0.0, 2.5) == Counter({vl.HEARTBEAT: 2})  # at 1 and 2 s


def test_ardupilot_request_data_stream_sets_whole_groups_and_is_not_answered() -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    assert v.handle(data_stream(1, 10), 0.0) == []  # RAW_SENSORS; no COMMAND_ACK for it
    due = run_for(v, 0.0, 1.0)
    for m in (vl.RAW_IMU, vl.SCALED_IMU2, vl.SCALED_IMU3, vl.SCALED_PRESSURE):
        assert due[m] == 10, vl.message_name(m)
    assert due[vl.ATTITUDE] == 0 and due[vl.HIGHRES_IMU] == 0
    # EXTRA1 is ATTITUDE with SIMSTATE (ArduPilot's own, not SIM_STATE) and AHRS2.
    v.handle(data_stream(10, 25), 1.0)
    due = run_for(v, 1.0, 2.0)
    assert due[vl.ATTITUDE] == due[vl.SIMSTATE] == due[vl.AHRS2] == 25
    assert due[vl.SIM_STATE] == 0
    # A group rate overrides what SET_MESSAGE_INTERVAL gave a member.
    v.handle(set_interval(vl.ATTITUDE, 5000), 2.0)
    v.handle(data_stream(10, 5), 2.0)
    assert v.interval_s(vl.ATTITUDE) == pytest.approx(0.2)
    # start_stop 0 stops it; start_stop 2 and an unknown stream are ignored; ALL sets all.
    v.handle(data_stream(1, 10, start=0), 2.0)
    assert v.interval_s(vl.RAW_IMU) is None
    v.handle(data_stream(1, 10, start=2), 2.0)
    v.handle(data_stream(99, 10), 2.0)
    assert v.interval_s(vl.RAW_IMU) is None
    v.handle(data_stream(vl.MAV_DATA_STREAM_ALL, 2), 2.0)
    for m in vl.AP_GROUP_OF:
        assert v.interval_s(m) == pytest.approx(0.5), vl.message_name(m)
    # Above 1000 Hz ArduPilot's 1000 // rate is 0 ms: off.
    v.handle(data_stream(10, 2000), 2.0)
    assert v.interval_s(vl.ATTITUDE) is None
    assert [r.result for r in v.requests][-1].startswith("no answer")


def test_px4_streams_its_defaults_from_the_start_and_no_imu() -> None:
    v = VehicleLike("px4")
    due = run_for(v, 0.0, 2.0)
    for m in (vl.ATTITUDE, vl.ATTITUDE_QUATERNION, vl.LOCAL_POSITION_NED, vl.GLOBAL_POSITION_INT):
        assert due[m] == 100, vl.message_name(m)
    assert due[vl.HEARTBEAT] == 2 and due[vl.EXTENDED_SYS_STATE] == 2
    assert not {vl.message_name(m) for m in due} & IMUS
    assert due[vl.HIL_STATE_QUATERNION] == 0
    assert run_for(VehicleLike("px4", hil_state=True), 0.0, 2.0)[vl.HIL_STATE_QUATERNION] == 50


def test_px4_set_message_interval_as_px4_reads_it() -> None:
    v = VehicleLike("px4")
    v.step(0.0)
    assert acks(v.handle(set_interval(vl.HIGHRES_IMU, 10_000), 0.0)) == [vl.MAV_RESULT_ACCEPTED]
    assert run_for(v, 0.0, 1.0)[vl.HIGHRES_IMU] == 100
    # Any negative interval stops; 0 is the mode's default (off for one without).
    v.handle(set_interval(vl.ATTITUDE, -2), 1.0)
    assert v.interval_s(vl.ATTITUDE) is None
    v.handle(set_interval(vl.ATTITUDE, 0), 1.0)
    assert v.interval_s(vl.ATTITUDE) == pytest.approx(0.02)
    v.handle(set_interval(vl.HIGHRES_IMU, 0), 1.0)
    assert v.interval_s(vl.HIGHRES_IMU) is None
    # HEARTBEAT, and a stream it does not have, FAILED; REQUEST_DATA_STREAM is ignored.
    assert acks(v.handle(set_interval(vl.HEARTBEAT, 100_000), 1.0)) == [vl.MAV_RESULT_FAILED]
    assert acks(v.handle(set_interval(vl.RAW_IMU, 100_000), 1.0)) == [vl.MAV_RESULT_FAILED]
    assert v.handle(data_stream(1, 10), 1.0) == []
    assert v.interval_s(vl.SCALED_IMU2) is None
    assert "ignored" in v.requests[-1].result


def test_other_commands_and_other_systems() -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    # For system 2: not ours, no answer.
    assert v.handle(set_interval(vl.ATTITUDE, 20_000, target=2), 0.0) == []
    assert v.interval_s(vl.ATTITUDE) is None and v.ignored == 1
    # Broadcast (0) is ours.
    assert acks(v.handle(set_interval(vl.ATTITUDE, 20_000, target=0), 0.0)) == [0]
    ack = v.handle(command(400, 1.0), 0.0)[0]  # arm: not something a replay vehicle does
    assert isinstance(ack, vl.Ack) and ack.result == vl.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    replies = v.handle(command(vl.MAV_CMD_REQUEST_MESSAGE, vl.AHRS2), 0.0)
    assert acks(replies) == [0] and vl.Once(vl.AHRS2) in replies
    assert acks(v.handle(command(vl.MAV_CMD_REQUEST_MESSAGE, 24), 0.0)) == [vl.MAV_RESULT_FAILED]
    replies = v.handle(command(vl.MAV_CMD_GET_MESSAGE_INTERVAL, vl.ATTITUDE), 0.0)
    assert vl.Interval(vl.ATTITUDE, 20_000) in replies
    replies = v.handle(command(vl.MAV_CMD_GET_MESSAGE_INTERVAL, vl.RAW_IMU), 0.0)
    assert vl.Interval(vl.RAW_IMU, -1) in replies  # ArduPilot: -1, can send but off
    replies = v.handle(command(vl.MAV_CMD_GET_MESSAGE_INTERVAL, 9999), 0.0)
    assert vl.Interval(9999, 0) in replies  # 0: cannot send it


@pytest.mark.parametrize("kind", vl.KINDS)
def test_a_reboot_goes_silent_restarts_boot_time_and_forgets(kind: vl.Kind) -> None:
    v = VehicleLike(kind, reboot_at_s=5.0)
    v.step(0.0)
    v.handle(set_interval(vl.SCALED_IMU2, 20_000), 0.0)
    before = run_for(v, 0.0, 5.0)
    assert before[vl.SCALED_IMU2] == 250 and v.boot_time_s(4.9) == pytest.approx(4.9)
    down = v.step(5.0)
    assert down.went_down and not down.due and v.reboots == [5.0]
    assert run_for(v, 5.001, 5.0 + vl.REBOOT_SILENCE_S) == Counter()
    # Heard while down: nobody is listening.
    assert v.handle(set_interval(vl.SCALED_IMU2, 20_000), 6.0) == [] and v.ignored == 1
    back = v.step(5.0 + vl.REBOOT_SILENCE_S)
    assert back.came_up and vl.HEARTBEAT in back.due
    assert v.boot_time_s(7.5) == pytest.approx(7.5 - 5.0 - vl.REBOOT_SILENCE_S)
    after = run_for(v, 6.6, 9.6)
    assert after[vl.SCALED_IMU2] == 0  # the request is forgotten
    if kind == "ardupilot":
        assert after == Counter({vl.HEARTBEAT: 3})
    else:
        assert after[vl.ATTITUDE] == 150  # PX4's defaults again
    assert run_for(v, 9.6, 20.0)[vl.HEARTBEAT] == 10  # and only one reboot


@pytest.mark.parametrize("kind", vl.KINDS)
def test_silent_sends_heartbeat_only_and_answers_nothing(kind: vl.Kind) -> None:
    v = VehicleLike(kind, silent=True)
    v.step(0.0)
    assert v.handle(set_interval(vl.ATTITUDE, 20_000), 0.0) == []
    assert v.handle(data_stream(vl.MAV_DATA_STREAM_ALL, 10), 0.0) == []
    assert v.handle(command(vl.MAV_CMD_REQUEST_MESSAGE, vl.ATTITUDE), 0.0) == []
    assert run_for(v, 0.0, 5.5) == Counter({vl.HEARTBEAT: 5})  # at 1 … 5 s
    assert [r.result for r in v.requests] == ["ignored (--silent)"] * 3


def test_a_stalled_host_skips_instead_of_sending_a_burst() -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    v.handle(set_interval(vl.ATTITUDE, 20_000), 0.0)
    assert run_for(v, 0.0, 1.0)[vl.ATTITUDE] == 50
    assert v.step(3.0).due.count(vl.ATTITUDE) == 1  # 2 s late: one, not a hundred
    assert run_for(v, 3.001, 4.011)[vl.ATTITUDE] == 50  # and the cadence goes on: 3.02 … 4.00 s


def test_summary_names_what_was_asked_and_sent() -> None:
    v = VehicleLike("ardupilot")
    v.step(0.0)
    v.handle(set_interval(vl.ATTITUDE, 20_000), 0.0)
    v.handle(set_interval(9999, 20_000), 0.0)
    for m in run_for(v, 0.0, 1.0).elements():
        v.note_sent(m)
    s = v.summary()
    assert s["messages"]["ATTITUDE"] == {"sent": 50, "asked_hz": 50.0, "rate_hz": 50.0}
    assert s["messages"]["HEARTBEAT"]["asked_hz"] is None
    assert [(r["subject"], r["result"]) for r in s["requests"]] == [("ATTITUDE", "ACCEPTED"),
                                                                    ("#9999", "FAILED")]


def test_bad_vehicles_are_refused() -> None:
    with pytest.raises(ValueError, match="kind"):
        VehicleLike("xplane")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="px4"):
        VehicleLike("ardupilot", hil_state=True)
    with pytest.raises(ValueError, match="reboot_at_s"):
        VehicleLike("px4", reboot_at_s=math.inf)


# --- the encodings, read back by the feed's decoders ---------------------------------------


def snapshot(like: str, profile: str, t: float) -> tuple[Snapshot, Any]:
    flight = Flight(PROFILES[profile], seed=4)
    state = flight.advance(t)
    return Snapshot(like, 12.345, state, flight.phase in vl.GROUND_PHASES, 1.7e9), state


def roundtrip(like: str, msg_id: int, snap: Snapshot) -> Any:
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = encode_vehicle_message(mav, msg_id, snap).pack(mav)
    out = mavlink2.MAVLink(None, 255, 0).parse_buffer(bytearray(buf))
    assert out and out[0].get_type() == vl.message_name(msg_id)
    return out[0]


@pytest.mark.parametrize("like", vl.KINDS)
def test_every_message_encodes_within_its_fields(like: str) -> None:
    messages = vl.AP_MESSAGES if like == "ardupilot" else vl.PX4_MESSAGES
    for profile, t in (("circuit", 3.0), ("circuit", 12.0), ("turns", 7.0),
                       ("turbulence", 20.0)):
        snap, _ = snapshot(like, profile, t)
        for m in messages:
            roundtrip(like, m, snap)


@pytest.mark.parametrize("name", ["RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3",
                                  "HIGHRES_IMU", "SIM_STATE", "ATTITUDE", "ATTITUDE_QUATERNION",
                                  "LOCAL_POSITION_NED", "AHRS2", "HIL_STATE_QUATERNION"])
def test_what_is_sent_decodes_to_the_flight(name: str) -> None:
    msg_id = {v: k for k, v in vl.NAMES.items()}[name]
    like = "px4" if name == "HIL_STATE_QUATERNION" else "ardupilot"
    snap, s = snapshot(like, "turns", 7.3)  # banked, in turbulence: every axis non-zero
    reading = decode(roundtrip(like, msg_id, snap))
    assert isinstance(reading, Reading), reading
    # mG and mrad/s are whole numbers (truncated, as a C cast does); the rest float32.
    force_tol = 2e-3 * G0_M_S2 if name in IMUS - {"HIGHRES_IMU"} else 1e-4
    rate_tol = 2e-3 if name in IMUS - {"HIGHRES_IMU"} else 1e-5
    if reading.specific_force_m_s2 is not None:
        assert reading.specific_force_m_s2 == pytest.approx(s.specific_force_m_s2, abs=force_tol)
    if reading.rates_rad_s is not None:
        assert reading.rates_rad_s == pytest.approx(s.rates_rad_s, abs=rate_tol)
    if reading.attitude_rad is not None:
        assert reading.attitude_rad == pytest.approx(s.attitude_rad, abs=1e-5)
    if reading.velocity_ned_m_s is not None:
        assert reading.velocity_ned_m_s == pytest.approx(s.velocity_ned_m_s, abs=0.011)
    if name in IMUS or name == "SIM_STATE":
        assert reading.specific_force_m_s2 is not None
    if reading.vehicle_time_s is not None:
        assert reading.vehicle_time_s == pytest.approx(snap.boot_s, abs=1e-3)


def test_landed_state_follows_the_flight() -> None:
    assert {p.name for p in PROFILES["circuit"].phases} >= vl.GROUND_PHASES
    for t, landed in ((3.0, True), (12.0, True), (30.0, False)):
        snap, _ = snapshot("ardupilot", "circuit", t)
        msg = roundtrip("ardupilot", vl.EXTENDED_SYS_STATE, snap)
        assert msg.landed_state == (1 if landed else 2)
        reading = decode(msg)
        assert isinstance(reading, Reading) and reading.landed is landed
        hb = roundtrip("ardupilot", vl.HEARTBEAT, snap)
        assert hb.system_status == (3 if landed else 4)  # STANDBY on the ground, ACTIVE flying


def test_px4_hil_state_accelerations_are_px4s_not_the_definitions() -> None:
    # PX4 fills x/y/zacc with the NED acceleration in whole m/s²: 0 standing still,
    # where the definition (mG of specific force) would say -1000.
    snap, _ = snapshot("px4", "circuit", 3.0)
    msg = roundtrip("px4", vl.HIL_STATE_QUATERNION, snap)
    assert (msg.xacc, msg.yacc, msg.zacc) == (0, 0, 0)
    snap, _ = snapshot("px4", "circuit", 12.0)  # the take-off roll: 2.5 m/s² forward
    assert roundtrip("px4", vl.HIL_STATE_QUATERNION, snap).xacc == 2


# --- the TCP port -----------------------------------------------------------------------


def until(what: Callable[[], bool], why: str, timeout_s: float = WAIT_S) -> None:
    end = time.monotonic() + timeout_s
    while not what():
        assert time.monotonic() < end, why
        time.sleep(0.01)


def test_the_tcp_port_takes_one_ground_station_at_a_time() -> None:
    link = TcpServerLink("127.0.0.1", 0)
    addr = ("127.0.0.1", link.port)
    a = socket.create_connection(addr, timeout=5)
    b = socket.create_connection(addr, timeout=5)  # waits in the backlog
    try:
        until(lambda: link.recv() == b"" and link.connected, "A never accepted")
        assert link.connections == 1 and link.write(b"to A")
        assert a.recv(16) == b"to A"
        a.close()
        until(lambda: link.recv() == b"" and link.connections == 2, "B never accepted")
        assert link.write(b"to B") and b.recv(16) == b"to B"
        # Rebooting: the connection closes and connecting is refused until it listens again.
        link.drop()
        assert b.recv(16) == b"" and not link.write(b"lost")
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(addr, timeout=5).close()
        link.listen()
        c = socket.create_connection(addr, timeout=5)
        until(lambda: link.recv() == b"" and link.connections == 3, "C never accepted")
        assert link.write(b"to C") and c.recv(16) == b"to C"
        c.close()
    finally:
        for s in (a, b):
            s.close()
        link.close()


# --- the command, a real process ----------------------------------------------------------


class Vehicle:
    """``feed-sim --like ...`` in its own process, and a pymavlink ground station."""

    def __init__(self, *argv: str) -> None:
        self.proc = subprocess.Popen([*CLI, *argv], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        assert self.proc.stdout is not None
        self.first_line = self.proc.stdout.readline().decode()  # printed once it is ready
        assert " as " in self.first_line, self.proc.communicate(timeout=30)
        self.conn: Any = None
        self.log: list[Any] = []  # every message heard, in order

    def tcp_port(self) -> int:
        m = re.search(r"tcpin:127\.0\.0\.1:(\d+)", self.first_line)
        assert m, self.first_line
        return int(m.group(1))

    def connect_tcp(self) -> None:
        # One attempt each time: while the vehicle reboots, connecting is refused.
        end = time.monotonic() + WAIT_S
        while True:
            try:
                self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.tcp_port()}",
                                                       source_system=255, source_component=190,
                                                       retries=0)
                return
            except OSError:
                assert time.monotonic() < end, "could not connect to the vehicle"
                assert self.proc.poll() is None, self.proc.communicate()
                time.sleep(0.05)

    def hear(self, done: Callable[[list[Any]], bool], why: str) -> list[Any]:
        """Messages until ``done(heard so far)``; bounded."""
        heard: list[Any] = []
        end = time.monotonic() + WAIT_S
        while not done(heard):
            assert time.monotonic() < end, f"{why}; heard {Counter(m.get_type() for m in heard)}"
            assert self.proc.poll() is None, self.proc.communicate()
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_type() != "BAD_DATA":
                heard.append(m)
                self.log.append(m)
        return heard

    def ack(self, cmd: int) -> Any:
        heard = self.hear(lambda h: any(m.get_type() == "COMMAND_ACK" and m.command == cmd
                                        for m in h), f"no COMMAND_ACK for {cmd}")
        return next(m for m in heard if m.get_type() == "COMMAND_ACK" and m.command == cmd)

    def set_interval(self, msg_id: int, interval_us: float) -> None:
        self.conn.mav.command_long_send(1, 1, vl.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                        interval_us, 0, 0, 0, 0, 0)

    def closed(self) -> bool:
        """Whether the vehicle closed our TCP connection (read without consuming)."""
        try:
            return bool(self.conn.port.recv(1, socket.MSG_PEEK) == b"")
        except BlockingIOError:
            return False
        except OSError:
            return True

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=60)
        assert self.proc.returncode == 0, err.decode()
        return self.first_line + out.decode()

    def kill(self) -> None:
        if self.conn is not None:
            self.conn.close()
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def count(heard: list[Any], name: str) -> int:
    return sum(m.get_type() == name for m in heard)


def boot_window(name: str, span_ms: int) -> Callable[[list[Any]], bool]:
    """Done once the messages ``name`` heard span ``span_ms`` of the vehicle's boot time."""
    def done(heard: list[Any]) -> bool:
        times = [m.time_boot_ms for m in heard if m.get_type() == name]
        return bool(times) and times[-1] - times[0] >= span_ms
    return done


def rate_in_boot_time(heard: list[Any], name: str, span_ms: int) -> float:
    times = [m.time_boot_ms for m in heard if m.get_type() == name]
    return sum(t < times[0] + span_ms for t in times) / (span_ms / 1000)


def test_ardupilot_streams_only_what_is_asked_at_the_rate_asked(tmp_path: Path) -> None:
    report = tmp_path / "report.json"
    v = Vehicle("--like", "ardupilot", "tcpin:127.0.0.1:0", "--report", str(report))
    try:
        v.connect_tcp()
        before = v.hear(lambda h: count(h, "HEARTBEAT") >= 2, "no HEARTBEATs")
        assert {m.get_type() for m in before} == {"HEARTBEAT"}
        hb = before[0]
        assert (hb.autopilot, hb.type) == (3, 1)  # ArduPilot, fixed wing
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1

        v.set_interval(vl.ATTITUDE, 20_000)
        assert v.ack(vl.MAV_CMD_SET_MESSAGE_INTERVAL).result == vl.MAV_RESULT_ACCEPTED
        # 50 Hz in the vehicle's time; a stalled host may skip some, so loosely and at
        # most three windows.
        rates = []
        for _ in range(3):
            rates.append(rate_in_boot_time(v.hear(boot_window("ATTITUDE", 2000), "no ATTITUDE"),
                                           "ATTITUDE", 2000))
            if 30 <= rates[-1] <= 70:
                break
        assert 30 <= rates[-1] <= 70, rates

        v.conn.mav.request_data_stream_send(1, 1, 1, 10, 1)  # RAW_SENSORS at 10 Hz
        heard = v.hear(lambda h: count(h, "RAW_IMU") > 0 and count(h, "SCALED_IMU2") > 0,
                       "RAW_SENSORS brought no RAW_IMU and SCALED_IMU2")
        assert not count(heard, "HIGHRES_IMU") and not count(heard, "COMMAND_ACK")
        raw = next(m for m in heard if m.get_type() == "RAW_IMU")
        assert -1100 < raw.zacc < -900  # mG: standing on the runway, about -1 g

        v.set_interval(9999, 20_000)  # no such message
        assert v.ack(vl.MAV_CMD_SET_MESSAGE_INTERVAL).result == vl.MAV_RESULT_FAILED
        text = v.stop()
    finally:
        v.kill()
    assert "as ardupilot on tcpin:127.0.0.1:" in text and "stopped by SIGTERM" in text
    assert "SET_MESSAGE_INTERVAL ATTITUDE 50 Hz: ACCEPTED" in text
    assert "REQUEST_DATA_STREAM RAW_SENSORS 10 Hz" in text
    assert "SET_MESSAGE_INTERVAL #9999 50 Hz: FAILED" in text
    rep = json.loads(report.read_text())
    assert rep["like"] == "ardupilot" and rep["connections"] == 1
    assert rep["messages"]["ATTITUDE"]["asked_hz"] == 50.0
    assert rep["messages"]["ATTITUDE"]["sent"] >= count(v.log, "ATTITUDE") > 50
    assert rep["messages"]["RAW_IMU"]["asked_hz"] == 10.0
    assert "HIGHRES_IMU" not in rep["messages"]


def test_ardupilot_reboot_closes_the_link_and_forgets_what_was_asked() -> None:
    v = Vehicle("--like", "ardupilot", "tcpin:127.0.0.1:0", "--reboot-at", "6")
    try:
        v.connect_tcp()
        v.set_interval(vl.ATTITUDE, 20_000)
        assert v.ack(vl.MAV_CMD_SET_MESSAGE_INTERVAL).result == vl.MAV_RESULT_ACCEPTED
        v.hear(lambda h: count(h, "ATTITUDE") >= 10, "no ATTITUDE")
        end = time.monotonic() + WAIT_S
        while not v.closed():  # the reboot closes our connection
            assert time.monotonic() < end, "the vehicle never closed the TCP connection"
            m = v.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                v.log.append(m)
        last_before = max(m.time_boot_ms for m in v.log if m.get_type() == "ATTITUDE")
        v.conn.close()
        v.connect_tcp()  # a new ground station, once it listens again
        again = v.hear(lambda h: count(h, "HEARTBEAT") >= 2, "no HEARTBEAT after the reboot")
        assert {m.get_type() for m in again} == {"HEARTBEAT"}  # nothing streamed unasked
        v.set_interval(vl.ATTITUDE, 20_000)
        assert v.ack(vl.MAV_CMD_SET_MESSAGE_INTERVAL).result == vl.MAV_RESULT_ACCEPTED
        heard = v.hear(lambda h: count(h, "ATTITUDE") >= 1, "no ATTITUDE after asking again")
        first_after = next(m.time_boot_ms for m in heard if m.get_type() == "ATTITUDE")
        assert first_after < last_before  # boot time started again
        text = v.stop()
    finally:
        v.kill()
    assert "2 ground station connections" in text and "rebooted at 6.0 s" in text


def test_px4_streams_its_defaults_over_udp_and_changes_them_on_request() -> None:
    gcs: Any = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                          source_component=190)
    port = gcs.port.getsockname()[1]
    v = Vehicle("--like", "px4", f"udpout:127.0.0.1:{port}", "--reboot-at", "8")
    v.conn = gcs
    try:
        heard = v.hear(lambda h: all(count(h, n) for n in ("ATTITUDE", "ATTITUDE_QUATERNION",
                                                             "LOCAL_POSITION_NED"))
                       and boot_window("ATTITUDE", 1000)(h), "PX4's default streams")
        assert not {m.get_type() for m in heard} & IMUS
        assert 30 <= rate_in_boot_time(heard, "ATTITUDE", 1000) <= 70
        hb = next(m for m in heard if m.get_type() == "HEARTBEAT")
        assert hb.autopilot == 12  # MAV_AUTOPILOT_PX4

        v.set_interval(vl.HIGHRES_IMU, 20_000)
        assert v.ack(vl.MAV_CMD_SET_MESSAGE_INTERVAL).result == vl.MAV_RESULT_ACCEPTED
        imu = next(m for m in v.hear(lambda h: count(h, "HIGHRES_IMU") > 0, "no HIGHRES_IMU")
                   if m.get_type() == "HIGHRES_IMU")
        assert imu.zacc == pytest.approx(-G0_M_S2, abs=0.01)  # standing still, m/s²

        # The reboot: silence, then the defaults again from boot time 0, the IMU forgotten.
        def rebooted(h: list[Any]) -> bool:
            t = [m.time_boot_ms for m in h if m.get_type() == "ATTITUDE"]
            return any(b < a for a, b in itertools.pairwise(t))
        heard = v.hear(rebooted, "no reboot")
        times = [m.time_boot_ms for m in heard if m.get_type() == "ATTITUDE"]
        restart = next(i for i in range(1, len(times)) if times[i] < times[i - 1])
        assert times[restart] < 500
        after = v.hear(boot_window("ATTITUDE", 1000), "no ATTITUDE after the reboot")
        assert not count(after, "HIGHRES_IMU")
        text = v.stop()
    finally:
        v.kill()
    assert "as px4 on udpout:127.0.0.1:" in text and "rebooted at 8.0 s" in text
    assert "SET_MESSAGE_INTERVAL HIGHRES_IMU 50 Hz: ACCEPTED" in text


def test_silent_vehicle_sends_heartbeat_only_and_never_answers() -> None:
    v = Vehicle("--like", "ardupilot", "tcpin:127.0.0.1:0", "--silent")
    try:
        v.connect_tcp()
        v.set_interval(vl.ATTITUDE, 20_000)
        v.conn.mav.request_data_stream_send(1, 1, vl.MAV_DATA_STREAM_ALL, 10, 1)
        heard = v.hear(lambda h: count(h, "HEARTBEAT") >= 3, "no HEARTBEATs")
        assert {m.get_type() for m in heard} == {"HEARTBEAT"}  # and no COMMAND_ACK
        text = v.stop()
    finally:
        v.kill()
    assert "--silent: HEARTBEAT only" in text and "ignored (--silent)" in text


@pytest.mark.parametrize(("argv", "names"), [
    (["--like", "xplane"], "default, ardupilot, px4"),
    (["--like", "ardupilot", "udpout:127.0.0.1:14550"], "tcpin:HOST:PORT"),
    (["--like", "px4", "tcpin:127.0.0.1:5760"], "udpout:HOST:PORT"),
    (["--like", "ardupilot", "tcpin:127.0.0.1:99999"], "PREFIX:HOST:PORT"),
    (["--like", "ardupilot", "--rate", "50"], "only with --like default"),
    (["--like", "px4", "--fault", "garbage"], "only with --like default"),
    (["--like", "px4", "--quaternion"], "only with --like default"),
    (["--reboot-at", "3"], "only with --like ardupilot or --like px4"),
    (["--silent"], "only with --like ardupilot or --like px4"),
    (["--like", "ardupilot", "--hil-state"], "only with --like px4"),
    (["--like", "px4", "--reboot-at", "0"], "> 0"),
    (["--like", "px4", "--reboot-at", "nan"], "> 0"),
    (["--like", "px4", "--reboot-at", "5"], "before the end"),  # --duration 0.1
])
def test_bad_like_arguments_are_one_line_and_exit_2(argv: list[str], names: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["feed-sim", "--duration", "0.1", *argv]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("stewart-hil feed-sim") and "\n" not in err
    assert names in err


def test_a_taken_port_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        port = holder.getsockname()[1]
        code = main(["feed-sim", "--like", "ardupilot", f"tcpin:127.0.0.1:{port}",
                     "--duration", "0.1"])
    err = capsys.readouterr().err.strip()
    assert code == EXIT_USAGE and "\n" not in err
    assert "cannot open MAVLink connection" in err
