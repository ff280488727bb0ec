"""Telemetry logs: the tlog format both ways, the replay feed, and record → replay end to end.

The format is checked against pymavlink's own reader and writer; the replay feed on
a clock the test sets; and ``follow --record`` against a real ``feed-sim`` process,
replayed by ``follow FILE.tlog`` on the wall clock and on the stepped clock.
"""

from __future__ import annotations

import csv
import io
import json
import os

# MAVLink 2 from the first packet, as the feed has it: pymavlink reads this on import.
os.environ["MAVLINK20"] = "1"

import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink2

from hil.cli import main
from hil.config import Config
from hil.errors import EXIT_OK, EXIT_USAGE, InputError
from hil.mavlink.replay import ReplayFeed, TlogLink, is_tlog_path
from hil.mavlink.signing import wall_ticks
from hil.mavlink.tlog import (
    Record,
    TlogWriter,
    decode,
    encode,
    open_writer,
    read_tlog,
    split_packets,
    stamp_us,
)

CLI = [sys.executable, "-m", "hil.cli"]
POSE_COLS = ("cmd_x_m", "cmd_y_m", "cmd_z_m", "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad")
RATE_HZ = 50.0
KEY = bytes(range(7, 39))
T0_US = 1_600_000_000_000_000  # 2020-09-13: a log recorded long before the test runs


def encoder(sysid: int = 1, compid: int = 1, key: bytes | None = None,
            wall_s: float | None = None) -> Any:
    enc = mavlink2.MAVLink(None, sysid, compid)
    if key is not None:
        enc.signing.secret_key = key
        enc.signing.sign_outgoing = True
        enc.signing.timestamp = wall_ticks(wall_s if wall_s is not None else time.time())
    return enc


def heartbeat(enc: Any, *, mavlink1: bool = False) -> bytes:
    # A fixed-wing (1) on ArduPilot (3): a vehicle the feed locks on.
    return bytes(enc.heartbeat_encode(1, 3, 0, 0, 4).pack(enc, force_mavlink1=mavlink1))


def attitude(enc: Any, k: int, *, mavlink1: bool = False) -> bytes:
    msg = enc.attitude_encode(20 * k, 0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0)
    return bytes(msg.pack(enc, force_mavlink1=mavlink1))


def bad_crc(packet: bytes) -> bytes:
    """The packet with its checksum's first byte flipped (before any signature)."""
    at = (10 if packet[0] == 0xFD else 6) + packet[1]
    return packet[:at] + bytes([packet[at] ^ 0xFF]) + packet[at + 1:]


class Clock:
    """The replay's clock, set by the test."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- the format ---------------------------------------------------------------------------


def some_packets() -> list[bytes]:
    enc = encoder()
    return [heartbeat(enc), attitude(enc, 1), attitude(enc, 2, mavlink1=True),
            attitude(encoder(key=KEY), 3), bad_crc(attitude(enc, 4))]


def test_records_round_trip_byte_exact() -> None:
    records = [Record(T0_US + 20_000 * i + i, p) for i, p in enumerate(some_packets())]
    data = encode(records)
    assert data[:8] == T0_US.to_bytes(8, "big") and data[8] == 0xFD  # the layout itself
    log = decode(data)
    assert list(log.records) == records and log.truncated_bytes == 0
    assert encode(log.records) == data
    assert log.span_s == pytest.approx((records[-1].t_us - T0_US) * 1e-6)


def test_a_log_cut_off_mid_record_keeps_the_whole_records() -> None:
    packets = some_packets()
    data = encode(Record(T0_US + i, p) for i, p in enumerate(packets))
    for cut in (5, 8, 12):  # inside the timestamp, after it, inside the packet
        log = decode(data[:-len(packets[-1]) - 8 + cut])
        assert [r.packet for r in log.records] == packets[:-1] and log.truncated_bytes == cut


def test_the_writer_writes_each_packet_of_a_datagram_as_it_came() -> None:
    enc = encoder()
    hb, a1, a2, a3 = heartbeat(enc), attitude(enc, 1), attitude(enc, 2), attitude(enc, 3)
    broken = bad_crc(a2)
    stream = io.BytesIO()
    w = TlogWriter(stream)
    w.received(hb + a1, 1_700_000_000.5, datagram=True)
    # A stray byte, a packet with a bad CRC, a good one and a truncated one.
    w.received(b"\x00" + broken + a3 + a1[:9], 1_700_000_000.52, datagram=True)
    w.sent(heartbeat(encoder(250, 191)), 1_700_000_000.53)
    t1, t2, t3 = (stamp_us(t) for t in (1_700_000_000.5, 1_700_000_000.52, 1_700_000_000.53))
    expected = encode([Record(t1, hb), Record(t1, a1), Record(t2, broken), Record(t2, a3),
                       Record(t3, heartbeat(encoder(250, 191)))])
    assert stream.getvalue() == expected
    assert (w.packets, w.sent_packets, w.skipped_bytes) == (5, 1, 1 + 9)
    assert t1 % 4 == 0  # as pymavlink writes them: the low bits are its link number


def test_the_writer_frames_a_byte_stream_across_chunks() -> None:
    packets = some_packets()
    wire = b"\x55\x00".join(packets)  # junk between packets, as a noisy serial line
    for size in (1, 7, 64, len(wire)):
        stream = io.BytesIO()
        w = TlogWriter(stream)
        done_at: list[int] = []  # chunk index that completes each packet
        end, n = 0, 0
        for c, i in enumerate(range(0, len(wire), size)):
            w.received(wire[i:i + size], 1_700_000_000.0 + c, datagram=False)
            while n < len(packets) and end + len(packets[n]) <= i + size:
                end += len(packets[n]) + 2
                done_at.append(c)
                n += 1
        log = decode(stream.getvalue())
        assert [r.packet for r in log.records] == packets
        assert [r.t_us for r in log.records] == [stamp_us(1_700_000_000.0 + c) for c in done_at]
        assert w.skipped_bytes == 2 * (len(packets) - 1)


def test_a_reconnected_stream_does_not_complete_the_old_ones_packet() -> None:
    enc = encoder()
    a, b = attitude(enc, 1), attitude(enc, 2)
    stream = io.BytesIO()
    w = TlogWriter(stream)
    w.received(a[:10], 1_700_000_000.0, datagram=False)
    w.new_stream()
    w.received(b, 1_700_000_001.0, datagram=False)
    assert [r.packet for r in decode(stream.getvalue()).records] == [b]
    assert w.skipped_bytes == 10


def test_split_packets_steps_over_junk_like_pymavlink() -> None:
    enc = encoder()
    a, b = attitude(enc, 1), attitude(enc, 2, mavlink1=True)
    packets, skipped, tail = split_packets(b"\x01\x02" + a + b"\x03" + b + a[:5])
    assert packets == [a, b] and skipped == 3 and tail == a[:5]


class FailingStream(io.BytesIO):
    def __init__(self) -> None:
        super().__init__()
        self.flushes = 0
        self.full = False

    def write(self, b: Any) -> int:
        if self.full:
            raise OSError(28, "No space left on device")
        return super().write(b)

    def flush(self) -> None:
        self.flushes += 1


def test_the_writer_flushes_every_second_and_a_full_disk_does_not_stop_the_run() -> None:
    enc = encoder()
    stream = FailingStream()
    w = TlogWriter(stream, flush_every_s=1.0)
    for i in range(31):  # 3 s of 10 Hz
        w.received(attitude(enc, i), 1_700_000_000.0 + 0.1 * i, datagram=True)
    assert stream.flushes == 3
    stream.full = True
    w.received(attitude(enc, 99), 1_700_000_003.2, datagram=True)  # must not raise
    assert w.error is not None and "No space left" in w.error and w.packets == 31
    w.close()


def test_pymavlink_reads_our_tlog(tmp_path: Path) -> None:
    path = tmp_path / "ours.tlog"
    enc = encoder()
    sent = [heartbeat(enc)] + [attitude(enc, k) for k in range(1, 20)]
    with open_writer(path) as w:
        for k, p in enumerate(sent):
            w.received(p, 1_700_000_000.0 + 0.02 * k, datagram=True)
    log = mavutil.mavlink_connection(str(path))
    got: list[Any] = []
    while (m := log.recv_match()) is not None:
        got.append(m)
    log.close()
    assert [bytes(m.get_msgbuf()) for m in got] == sent
    assert [m.get_type() for m in got] == ["HEARTBEAT"] + ["ATTITUDE"] * 19
    assert [m._timestamp for m in got] == pytest.approx(
        [1_700_000_000.0 + 0.02 * k for k in range(20)], abs=5e-6)


def test_we_read_a_tlog_pymavlink_wrote(tmp_path: Path) -> None:
    # pymavlink writes a tlog as it parses a link ('>Q' µs + each message): here a
    # stream of raw packets, as from a serial line, read through its mavlogfile.
    raw, path = tmp_path / "wire.raw", tmp_path / "theirs.tlog"
    enc = encoder()
    sent = [heartbeat(enc)] + [attitude(enc, k) for k in range(1, 20)]
    sent.insert(3, attitude(enc, 2, mavlink1=True))
    raw.write_bytes(b"".join(sent))
    before = time.time()
    wire = mavutil.mavlink_connection(str(raw), notimestamps=True)
    wire.setup_logfile(str(path))
    parsed: list[bytes] = []
    while (m := wire.recv_match()) is not None:
        parsed.append(bytes(m.get_msgbuf()))
    wire.logfile.close()
    wire.close()
    after = time.time()
    assert parsed == sent
    log = read_tlog(path)
    assert [r.packet for r in log.records] == sent
    assert all(before - 1e-5 <= r.t_s <= after for r in log.records)
    # And what the feed decodes from them is what was sent.
    parser = mavlink2.MAVLink(None, 250, 191)
    msgs = [parser.parse_buffer(bytearray(r.packet))[0] for r in log.records]
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] + ["ATTITUDE"] * 20


# --- the replay feed ----------------------------------------------------------------------


def write_log(path: Path, records: list[Record]) -> None:
    path.write_bytes(encode(records))


def flight_log(n: int = 50) -> list[Record]:
    """A HEARTBEAT at the log's start, then ATTITUDE k (roll 0.01·k rad) at 0.1 + 0.02·k s."""
    enc = encoder()
    return [Record(T0_US, heartbeat(enc))] + [
        Record(T0_US + 100_000 + 20_000 * k, attitude(enc, k)) for k in range(n)]


def test_the_replay_yields_the_logs_newest_sample_at_each_time(tmp_path: Path,
                                                              config: Config) -> None:
    path = tmp_path / "flight.tlog"
    write_log(path, flight_log())
    clock = Clock(100.0)
    with ReplayFeed(path, config.mavlink, clock=clock) as feed:
        assert feed.poll() is None and feed.source == (1, 1)  # the log's start: locked
        last = -1
        # Between the samples' times, and several samples per poll (a slow tick).
        for t in [0.09, 0.11, 0.115, 0.13, 0.19, 0.31, 0.32, 0.405, 0.75, 1.03, 1.079, 1.085]:
            clock.t = 100.0 + t
            newest = min(int((t - 0.1) / 0.02 + 1e-9), 49) if t >= 0.1 else -1
            s = feed.poll()
            if newest == last:
                assert s is None, t
            else:
                assert s is not None and s.attitude_rad[0] == pytest.approx(0.01 * newest), t
            last = newest
        assert feed.ended and feed.ok
        clock.t = 100.0 + 1.08 + config.mavlink.loss_timeout_s + 0.01
        assert feed.poll() is None and feed.lost  # the log is over: as a loss
        assert feed.heartbeats_sent == 0 and feed.link.discarded_writes == 0  # sends nothing
        summary = feed.summary()
    assert summary["accepted"] == {"ATTITUDE": 50} and summary["loss_events"] == 1
    assert summary["replay"]["records"] == 51 and summary["replay"]["played"] == 51
    assert summary["replay"]["span_s"] == pytest.approx(1.08)


def test_the_link_plays_by_the_clock_and_keeps_file_order() -> None:
    enc = encoder()
    a = [attitude(enc, k) for k in range(4)]
    # The third record's time steps back (a wall clock set back): it goes with the second.
    clock = Clock(5.0)
    link = TlogLink([Record(T0_US, a[0]), Record(T0_US + 50_000, a[1]),
                     Record(T0_US + 30_000, a[2]), Record(T0_US + 80_000, a[3])], clock)
    assert link.recv() == a[0] and link.recv() == b""  # the first recv starts the log
    clock.t = 5.0499
    assert link.recv() == b""
    clock.t = 5.0501
    assert [link.recv(), link.recv(), link.recv()] == [a[1], a[2], b""]
    assert link.log_time_s() == pytest.approx(T0_US * 1e-6 + 0.0501)
    clock.t = 6.0
    assert link.recv() == a[3] and link.recv() == b"" and link.ended


def test_a_replay_drops_what_the_live_feed_dropped_and_checks_old_signatures(
        tmp_path: Path, config: Config) -> None:
    t0 = T0_US * 1e-6
    enc = encoder(key=KEY, wall_s=t0)  # signed when the log was recorded, years ago
    records = [Record(T0_US, heartbeat(enc))]
    for k in range(30):
        enc.signing.timestamp = max(enc.signing.timestamp, wall_ticks(t0 + 0.02 * k))
        records.append(Record(T0_US + 20_000 * k, attitude(enc, k)))
    records.insert(5, Record(T0_US + 70_000, bad_crc(attitude(enc, 90))))
    records.insert(9, Record(T0_US + 130_000, attitude(encoder(), 91)))  # unsigned
    path = tmp_path / "signed.tlog"
    write_log(path, records)
    clock = Clock(0.0)
    with ReplayFeed(path, config.mavlink, signing_key=KEY, clock=clock) as feed:
        for i in range(100):
            clock.t = 0.01 * i
            feed.poll()
        s = feed.summary()
    assert s["accepted"] == {"ATTITUDE": 30} and s["signing"]
    assert {k: v for k, v in s["drops"].items() if v} == {"crc": 1, "unsigned": 1}


def test_what_names_a_log() -> None:
    assert is_tlog_path("flight.TLOG") and is_tlog_path("/no/such/dir/x.tlog")
    assert not is_tlog_path("udpin:127.0.0.1:14550") and not is_tlog_path("/dev/ttyUSB0")
    assert is_tlog_path(__file__)  # an existing file, whatever its name


# --- follow: bad input ---------------------------------------------------------------------


def _noise(path: Path) -> Path:
    path.write_bytes(random.Random(3).randbytes(4096))
    return path


def _empty(path: Path) -> Path:
    path.write_bytes(b"")
    return path


@pytest.mark.parametrize(("make", "says"), [
    (lambda d: d / "missing.tlog", "no such file"),
    (lambda d: _noise(d / "noise.tlog"), "not a tlog"),
    (lambda d: _noise(d / "noise.bin"), "not a tlog"),
    (lambda d: _empty(d / "empty.tlog"), "empty"),
])
def test_a_bad_log_is_refused_before_anything_moves(
        make: Any, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = make(tmp_path)
    out = tmp_path / "out"
    code = main(["follow", str(path), "--backend", "mirror", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == EXIT_USAGE == InputError.exit_code
    assert "\n" not in err and err.startswith("stewart-hil follow: replay") and says in err
    if says == "not a tlog":
        assert "64-bit big-endian µs UNIX time" in err  # what a tlog is
    assert not (out / "telemetry.csv").exists()  # no run: nothing moved


@pytest.mark.parametrize("record", ["no/such/dir/x.tlog", "."])
def test_a_record_path_that_cannot_be_written_is_refused_before_the_link_opens(
        record: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = free_port()
    out = tmp_path / "out"
    code = main(["follow", f"udpin:127.0.0.1:{port}", "--record", str(tmp_path / record),
                 "--backend", "mirror", "--duration", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == EXIT_USAGE and "\n" not in err and err.startswith("stewart-hil follow: --record")
    assert "cannot write" in err and not (out / "telemetry.csv").exists()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # the port was never taken


def test_record_with_a_replay_is_refused(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "flight.tlog"
    write_log(path, flight_log())
    code = main(["follow", str(path), "--record", str(path), "--backend", "mirror"])
    assert code == EXIT_USAGE and "--record" in capsys.readouterr().err
    assert read_tlog(path).records == tuple(flight_log())  # and the log is untouched


# --- record, then replay, end to end ----------------------------------------------------------


def read_run(out: Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    return (json.loads((out / "summary.json").read_text()),
            list(csv.DictReader((out / "telemetry.csv").open())))


def follow_ticks(rows: list[dict[str, str]]) -> dict[int, np.ndarray]:
    """Follow-phase poses by motion tick: the tick less the deadlines skipped so far, the
    time the run's motion (and the log's packets, in a replay) is stamped in."""
    out: dict[int, np.ndarray] = {}
    lag = 0
    for r in rows:
        lag += int(r["skipped"] or 0)
        if r["phase"] == "follow":
            k = round(float(r["t_s"]) * RATE_HZ) - lag
            out[k] = np.array([float(r[c]) for c in POSE_COLS])
    return out


def skipped(rows: list[dict[str, str]]) -> int:
    return sum(int(r["skipped"] or 0) for r in rows)


def udp_bound(port: int) -> bool:
    want = f":{port:04X}"
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        if any(line.split()[1].endswith(want) for line in lines):
            return True
    return False


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``follow --record`` beside a real ``feed-sim`` process: (the tlog, the run's out).

    A host so busy that the live run stalls past the run loop's limit (it then returns
    home, exit 1, as it must) leaves no recording to compare: that run is done again,
    up to three times in all."""
    for attempt in range(3):
        d = tmp_path_factory.mktemp(f"recorded{attempt}")
        code, err = record_live(d)
        if code == EXIT_OK:
            return d / "x.tlog", d / "A"
        written = d / "A" / "summary.json"
        assert written.exists(), err
        summary = json.loads(written.read_text())
        assert summary["stopped_by"] == "stall", err
    pytest.fail(f"three live runs stalled: {summary['faults']}")


def record_live(d: Path) -> tuple[int, bytes]:
    port, tlog, out = free_port(), d / "x.tlog", d / "A"
    follow = subprocess.Popen(
        [*CLI, "follow", f"udpin:127.0.0.1:{port}", "--record", str(tlog), "--duration", "6",
         "--backend", "mirror", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    vehicle: subprocess.Popen[bytes] | None = None
    try:
        end = time.monotonic() + 60
        while not udp_bound(port):
            assert follow.poll() is None, follow.communicate()
            assert time.monotonic() < end, "follow did not bind its port"
            time.sleep(0.02)
        vehicle = subprocess.Popen([*CLI, "feed-sim", f"udpout:127.0.0.1:{port}", "--profile",
                                    "turns", "--duration", "60"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        _, err = follow.communicate(timeout=120)
        vehicle.send_signal(signal.SIGTERM)
        vehicle.communicate(timeout=30)
    finally:
        for p in (follow, vehicle):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    return follow.returncode, err


def assert_same_telemetry(a: list[dict[str, str]], b: list[dict[str, str]]) -> float:
    """B's follow poses match A's at the same motion tick within one tick's motion: per
    axis, |A − B| ≤ (1 + deadlines skipped in either run) × A's largest change between two
    ticks. A packet read by A's poll at tick k is played by B's at k or k + 1 (B's ticks
    run at their own lateness), and a skipped deadline shifts a run's motion against the
    packets' times by a tick. Returns the worst |A − B| as a fraction of that one tick."""
    pa, pb = follow_ticks(a), follow_ticks(b)
    common = sorted(set(pa) & set(pb))
    assert len(common) >= 0.95 * len(pb) and len(common) > 250  # 6 s at 50 Hz
    ka = sorted(pa)
    step = np.abs(np.diff(np.array([pa[k] for k in ka]), axis=0)).max(axis=0)
    diff = np.abs(np.array([pa[k] - pb[k] for k in common])).max(axis=0)
    assert step.max() > 1e-4  # it moved: the comparison means something
    allowed = (1 + skipped(a) + skipped(b)) * step + 1e-9
    assert (diff <= allowed).all(), (diff, allowed)
    return float((diff / step).max())


def assert_same_feed(fa: dict[str, Any], fb: dict[str, Any]) -> None:
    assert fb["source"] == fa["source"] == [1, 1]
    assert fb["drops"] == fa["drops"] and fb["loss_events"] >= fa["loss_events"]
    # The replay's run can end before the log's last packets (the live run's skipped
    # deadlines made it longer; each park is planned from its own state): every packet
    # it played was accepted as it was live, and each it did not could be one less.
    unplayed = fb["replay"]["records"] - fb["replay"]["played"]
    for kind, n in fa["accepted"].items():
        assert n - unplayed <= fb["accepted"].get(kind, 0) <= n, kind


def assert_played_until_the_end(tlog: Path, sb: dict[str, Any],
                                rows: list[dict[str, str]]) -> None:
    """Every record whose log time came before the replay's last tick was played."""
    log = read_tlog(tlog)
    last_s = float(rows[-1]["t_s"]) - 2 / RATE_HZ
    due = sum(1 for r in log.records if (r.t_us - log.start_us) * 1e-6 <= last_s)
    assert sb["feed"]["replay"]["played"] >= due


def test_a_recorded_tlog_replays_to_the_same_telemetry(
        recorded: tuple[Path, Path], tmp_path: Path) -> None:
    tlog, a_dir = recorded
    sa, ra = read_run(a_dir)
    log = read_tlog(tlog)
    assert sa["record"]["packets"] == len(log.records) and sa["record"]["error"] is None
    # Our own packets too (the HEARTBEATs): the first marks the run's start in the log.
    assert sa["record"]["sent_packets"] >= sa["feed"]["heartbeats_sent"] >= 5
    assert sa["record"]["skipped_bytes"] == 0
    b_dir = tmp_path / "B"
    code = main(["follow", str(tlog), "--duration", "6", "--backend", "mirror",
                 "--out", str(b_dir), "--quiet"])
    sb, rb = read_run(b_dir)
    assert code == EXIT_OK, sb["faults"]
    assert sb["limit_violations"] == 0 and sb["faults"] == [] and sb["follow"]["parked"]
    assert sb["feed"]["heartbeats_sent"] == 0 and sb["feed"]["replay"]["discarded_writes"] == 0
    assert_same_telemetry(ra, rb)
    assert_same_feed(sa["feed"], sb["feed"])
    assert_played_until_the_end(tlog, sb, rb)


def test_a_replay_on_the_stepped_clock_is_repeatable_and_ends_after_its_log(
        recorded: tuple[Path, Path], tmp_path: Path) -> None:
    tlog, a_dir = recorded
    _, ra = read_run(a_dir)
    runs = []
    for name in ("C1", "C2"):
        out = tmp_path / name
        code = main(["follow", str(tlog), "--clock", "sim", "--backend", "mirror",
                     "--out", str(out), "--quiet"])
        assert code == EXIT_OK
        runs.append(read_run(out))
    (s1, r1), (_, r2) = runs
    strip = ("late_ms", "sent_late_ms")
    assert [{k: v for k, v in r.items() if k not in strip} for r in r1] == \
           [{k: v for k, v in r.items() if k not in strip} for r in r2]
    # Without --duration: the whole log, then lost, faded to neutral, at rest, parked.
    events = [e["event"] for e in s1["follow"]["events"]]
    assert events[events.index("feed lost"):] == [
        "feed lost", "cue fading_out", "cue holding", "at neutral", "park", "descend", "home"]
    assert s1["follow"]["parked"] and s1["feed"]["replay"]["ended"]
    span = read_tlog(tlog).span_s
    lost_at = next(e["t_s"] for e in s1["follow"]["events"] if e["event"] == "feed lost")
    assert span < lost_at <= span + 0.5 + 2 / RATE_HZ  # loss_timeout_s after the last packet
    # And the stepped clock's replay is the live run's telemetry too (over A's 6 s).
    cut = [r for r in r1 if float(r["t_s"]) < float(s1["follow"]["follow_start_s"]) + 6.0]
    assert_same_telemetry(ra, cut)
