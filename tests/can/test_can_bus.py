"""Which bus opens (options, python-can's env and config file, [can]), the traffic log,
and the echo filter for interfaces that hand a process its own frames back."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import can
import pytest

from hil.canmaster.bus import MasterNetwork, TrafficLog, check_log_path, open_bus, resolve_settings
from hil.canmaster.canconfig import CanConfig
from hil.canmaster.frames import rpdo1, sync
from hil.errors import BackendError, InputError


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    for key in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # ~/can.conf, ~/.canrc are looked up here
    monkeypatch.chdir(tmp_path)  # and ./can.ini
    monkeypatch.setattr(can, "rc", {})
    return tmp_path


def test_defaults_come_from_the_can_section(clean_env: Path) -> None:
    s = resolve_settings(CanConfig(), {})
    assert (s.interface, s.channel, s.bitrate) == ("virtual", "stewart-hil", 1_000_000)
    assert s.sources == {"interface": "[can]", "channel": "[can]", "bitrate": "[can]"}


def test_environment_then_options(clean_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", "239.74.163.9")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    s = resolve_settings(CanConfig(), {})
    assert (s.interface, s.channel, s.bitrate) == ("udp_multicast", "239.74.163.9", 500_000)
    assert set(s.sources.values()) == {"python-can"}
    s = resolve_settings(CanConfig(), {"interface": "virtual", "bitrate": 250_000})
    # The env's channel belongs to udp_multicast; virtual falls back to [can]'s own.
    assert (s.interface, s.channel, s.bitrate) == ("virtual", "stewart-hil", 250_000)
    assert s.sources == {"interface": "option", "channel": "[can]", "bitrate": "option"}


def test_can_config_json_and_config_file(clean_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (clean_env / "can.conf").write_text("[default]\ninterface = socketcan\nchannel = vcan0\n"
                                        "bitrate = 125000\n")
    s = resolve_settings(CanConfig(), {})
    assert (s.interface, s.channel, s.bitrate) == ("socketcan", "vcan0", 125_000)
    monkeypatch.setenv("CAN_CONFIG", '{"interface": "virtual", "channel": "from-json"}')
    s = resolve_settings(CanConfig(), {})
    assert (s.interface, s.channel, s.bitrate) == ("virtual", "from-json", 125_000)
    # Only the interface is given: a channel named for another interface is not taken.
    s = resolve_settings(CanConfig(), {"interface": "udp_multicast"})
    assert s.channel is None and s.interface == "udp_multicast"


def test_bad_settings_are_refused(clean_env: Path) -> None:
    with pytest.raises(InputError, match="unknown python-can interface 'nope'"):
        resolve_settings(CanConfig(), {"interface": "nope"})
    with pytest.raises(InputError, match=r"outside 10000\.\.1000000"):
        resolve_settings(CanConfig(), {"bitrate": 2_000_000})
    with pytest.raises(InputError, match=r"one of \.asc, \.blf, \.log"):
        check_log_path("traffic.txt")


def test_socketcan_without_kernel_support_names_the_cause(clean_env: Path) -> None:
    s = resolve_settings(CanConfig(), {"interface": "socketcan", "channel": "vcan-none-here"})
    try:
        bus = open_bus(s)
    except BackendError as exc:
        assert "socketcan:vcan-none-here" in str(exc)
        return
    bus.shutdown()  # a kernel with CAN and such an interface: nothing to check here
    pytest.skip("this kernel opened the socketcan interface")


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_echoes_are_dropped_and_everything_is_logged_once(tmp_path: Path, suffix: str,
                                                          channel: str) -> None:
    # receive_own_messages=True on the virtual bus behaves like udp_multicast does always.
    path = tmp_path / f"traffic{suffix}"
    log = TrafficLog(path)
    net = MasterNetwork(can.Bus(interface="virtual", channel=channel, receive_own_messages=True), log)
    peer = can.Bus(interface="virtual", channel=channel)
    got: list[int] = []
    net.subscribe(0x181, lambda cob, data, ts: got.append(cob))
    net.subscribe(0x201, lambda cob, data, ts: got.append(cob))
    net.expect_length(0x181, 6)
    net.start()
    try:
        net.send_frame(rpdo1(1, 0x0F, 1234))
        net.send_frame(sync())
        peer.send(can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x181, data=bytes(3), is_extended_id=False))  # bad length
        peer.send(can.Message(arbitration_id=0x181, data=bytes(9)[:8], is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=True))  # 29-bit alias
        deadline = time.monotonic() + 2.0
        while net.received < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        net.close()
        peer.shutdown()
        log.stop()
    assert net.echoes == 2  # our RPDO and SYNC came back and were recognised
    assert got == [0x181]  # neither the wrong lengths nor the 29-bit id
    assert net.malformed == 2
    msgs = list(can.LogReader(str(path)))
    ids = [m.arbitration_id for m in msgs]
    assert ids.count(0x201) == 1 and ids.count(0x080) == 1  # once each, not twice
    assert ids.count(0x181) == 4 and len(msgs) == 6
    assert [m.is_rx for m in msgs[:2]] == [False, False] or suffix == ".log"


def test_log_survives_channel_names_with_long_trailing_digits(tmp_path: Path) -> None:
    # python-can numbers a BLF/ASC channel by a name's trailing digits; these overflow it.
    for suffix in (".blf", ".asc", ".log"):
        log = TrafficLog(tmp_path / f"t{suffix}")
        log(can.Message(arbitration_id=0x201, data=b"\x0f\x00\x01\x00\x00\x00",
                        is_extended_id=False, channel="can-test-3f2a9177431234"))
        log(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False, channel="can0"))
        log.stop()
        got = list(can.LogReader(str(tmp_path / f"t{suffix}")))
        assert [m.arbitration_id for m in got] == [0x201, 0x080]


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_log_stamps_never_go_back(tmp_path: Path, suffix: str) -> None:
    # A frame logged after a later one (the receiver thread behind the cycle) keeps the
    # later stamp, so no writer takes it for an absolute time.
    log = TrafficLog(tmp_path / f"t{suffix}")
    for ts in (100.0, 100.5, 99.0, 101.0):
        log(can.Message(timestamp=ts, arbitration_id=0x701, data=b"\x00", is_extended_id=False))
    log.stop()
    got = [m.timestamp for m in can.LogReader(str(tmp_path / f"t{suffix}"))]
    assert [b - a for a, b in itertools.pairwise(got)] == pytest.approx([0.5, 0.0, 0.5],
                                                                                  abs=1e-5)


def test_log_takes_the_clock_it_is_given(tmp_path: Path) -> None:
    now = [0.0]
    log = TrafficLog(tmp_path / "t.log", clock=lambda: now[0])
    for k in range(3):
        now[0] = 0.02 * k
        log(can.Message(timestamp=1.8e9, arbitration_id=0x080, data=b"", is_extended_id=False))
    log.stop()
    got = [m.timestamp for m in can.LogReader(str(tmp_path / "t.log"))]
    assert got == pytest.approx([0.0, 0.02, 0.04])


def test_an_unwritable_log_is_one_input_error(tmp_path: Path) -> None:
    blocker = tmp_path / "plain-file"
    blocker.write_text("")
    with pytest.raises(InputError, match=r"--can-log .*plain-file/x\.asc"):
        TrafficLog(blocker / "x.asc")


def test_the_receiver_hands_nothing_over_while_the_gate_is_held(channel: str) -> None:
    # The cycle holds the gate over its burst; a frame that comes meanwhile waits, then
    # is dispatched as ever.
    net = MasterNetwork(can.Bus(interface="virtual", channel=channel))
    peer = can.Bus(interface="virtual", channel=channel)
    got: list[float] = []
    net.subscribe(0x181, lambda cob, data, ts: got.append(time.monotonic()))
    net.start()
    try:
        with net.rx_gate:
            peer.send(can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=False))
            time.sleep(0.2)
            assert got == [] and net.received == 0
            opened = time.monotonic()
        deadline = time.monotonic() + 2.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(got) == 1 and got[0] >= opened and net.received == 1
    finally:
        net.close()
        peer.shutdown()
