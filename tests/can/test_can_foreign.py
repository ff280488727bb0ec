"""The master against drives it did not write: six canopen LocalNode drives of another make
(tests/can/foreign_drive.py) on the virtual bus, in this process, on the wall clock.

Each test here names the numbered failure of the issue it shows (all of them failed on the
master before the drive table): 1 units and reference, 2 manufacturer objects, 3 0x60C2, 4 PDO
parameters while valid, 5 optional objects, 6 the drive's own safety net, 7 the enable walk in
seconds and out of QUICK STOP ACTIVE, 8 EMCY warnings, 9 unexpected node ids, 10 error frames.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from firmware_proto import DriveGroup, LeadScrewPlant
from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster.backend import CanBackend
from hil.canmaster.units import LegUnits
from hil.cli import main
from hil.config import Config, load_config
from hil.errors import BackendError
from hil.geometry import Platform
from tests.can import foreign_drive as fd
from tests.can.foreign_drive import ForeignDrives, ForeignParams

IDS = [21, 22, 23, 24, 25, 26]
CPM, POL, OFF = 819200, -1, 150_000
FOREIGN_UNITS = LegUnits(CPM, POL, OFF)
START = (0.010, 0.011, 0.012, 0.013, 0.014, 0.015)


def drive_table(ids: list[int] = IDS, *, homing: str = "absolute", own: tuple[int, ...] = (),
                extra: str = "") -> str:
    # The double applies a target at the SYNC and follows it with a 10 ms lag: its reading runs one
    # tick behind, where this project's drive (interpolating, a 50 Hz servo frame) runs two.
    lines = ["[can]", f"node_ids = {ids}", "sdo_timeout_s = 1.0", "drive_lag_s = 0.0", extra]
    for n in ids:
        lines += ["[[can.drive]]", f"node_id = {n}"]
        if n in own:
            continue  # this project's units: the table's defaults
        lines += [f"counts_per_m = {CPM}", f"polarity = {POL}", f"offset_counts = {OFF}"]
        if homing == "cia402":
            lines += ['homing = "cia402"', "homing_method = 18", "homing_speed_switch_m_s = 0.05",
                      "homing_timeout_s = 10.0"]
    return "\n".join(lines) + "\n"


@pytest.fixture
def table_config(tmp_path: Path) -> Callable[..., Config]:
    def make(**kw: Any) -> Config:
        p = tmp_path / "drives.toml"
        p.write_text(drive_table(**kw))
        return load_config(p)
    return make


@pytest.fixture
def foreign(channel: str) -> Iterator[Callable[..., ForeignDrives]]:
    made: list[ForeignDrives] = []

    def start(ids: list[int] = IDS, **params: Any) -> ForeignDrives:
        starts = params.pop("start", START)
        group = ForeignDrives([ForeignParams(n, start_stroke_m=s, **params)
                               for n, s in zip(ids, starts, strict=False)], channel=channel)
        made.append(group.start())
        return group

    yield start
    for g in made:
        g.stop()


def external(config: Config, platform: Platform, channel: str, **options: Any) -> CanBackend:
    opts: dict[str, Any] = {"channel": channel, "clock": "wall", "drives": "external",
                            "peer_in_process": True}
    opts.update(options)
    # The foreign drives' heartbeats come from a canopen timer thread in this test's own
    # process: two busy loops beside a two-worker run held it 514 ms, past the 350 ms a
    # real drive's hardware-timed heartbeat is allowed. None of these tests is about a
    # lost heartbeat (tests/can/test_can_faults.py is), so the master waits 2 s here.
    config = config.replace("can", heartbeat_timeout_s=2.0)
    return CanBackend(config, platform, BackendOptions(opts))


def follow(b: CanBackend, strokes: Callable[[float], tuple[float, ...]], seconds: float) -> float:
    """Command strokes(t) at the backend's rate for ``seconds`` of wall time; the worst
    |measured - commanded| of the last half, mm."""
    period = b.period_s
    t0 = time.monotonic()
    worst = 0.0
    k = 0
    while (t := k * period) < seconds:
        wait = t0 + t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        s = strokes(t)
        b.write(Setpoint(t, s, (0.0,) * 6, (1500.0,) * 6))
        fb = b.read(t)
        if t > seconds / 2:
            cmd = strokes(t - 0.06)  # the legs lag by about three ticks
            worst = max(worst, max(abs(m - c) for m, c in zip(fb.stroke_m, cmd, strict=True)))
        k += 1
    return 1000 * worst


def writes_of(d: fd.ForeignDrive) -> dict[tuple[int, int], bytes]:
    return {(i, s): b for i, s, b in d.sdo_writes}


# -- 1-6: bring-up as the drives come, in their units -------------------------------------
def test_foreign_drives_come_up_in_their_own_units(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    group = foreign(encoder="absolute")
    b = external(table_config(), platform, channel)
    try:
        b.connect()
        tpdo2 = [d.counters.tpdos_sent[2] for d in group.drives]
        fb = b.enable()
        # 1: read in the leg's frame (819200 counts/m, falling, 150000 at 0), not 1 count = 1 um.
        assert fb.stroke_m == pytest.approx(START, abs=2e-6)
        err = follow(b, lambda t: tuple(s + 0.02 * min(t, 1.0) for s in START), 2.0)
        assert err < 2.0
        b.disable()
    finally:
        b.close()
    s = b.summary()
    assert s["fault"] is None
    for leg, n in enumerate(IDS):
        d = group.drive(n)
        w = writes_of(d)
        # 1: the legs really went there, counted the drive's way.
        assert d.stroke_m == pytest.approx(START[leg] + 0.02, abs=0.5e-3)
        assert d.min_stroke_m >= 0.0 and d.max_abs_stroke_m <= 0.19
        assert w[(0x607D, 1)] == (OFF - round(0.19 * CPM)).to_bytes(4, "little", signed=True)
        assert w[(0x607D, 2)] == OFF.to_bytes(4, "little", signed=True)
        assert w[(0x6065, 0)] == (4096).to_bytes(4, "little")  # 5 mm in its units
        # 2: the manufacturer area is another make's: node id and bit rate never written.
        assert d.node_id_written is None and d.bitrate_written is None
        assert not any(0x2000 <= i < 0x6000 for i, _ in w)
        # 3: 0x60C2 at the index this drive takes (-3), read back.
        assert d.value(0x60C2, 1) == 20 and d.value(0x60C2, 2) == -3
        # 4: TPDO1 mapped with its parameters written while it was not valid (the drive refuses
        # them otherwise), and the asynchronous TPDO2 it came with switched off.
        assert d.value(0x1800, 1) == 0x180 + n and d.value(0x1800, 3) == 0 and d.value(0x1800, 5) == 0
        assert d.value(0x1801, 1) & 0x80000000
        # 6: its own safety net, written and read back.
        assert d.value(0x6007) == 3 and d.value(0x1029, 1) == 0 and d.value(0x1400, 5) == 200
        hb_ms = round(b.cfg.heartbeat_timeout_s * 1000)  # 2000 here, see external()
        assert ((0x1016, 1, ((127 << 16) | hb_ms).to_bytes(4, "little")) in d.sdo_writes
                and d.value(0x1016, 1) == 0)  # consumer on for the run, off after a clean one
        assert d.value(0x1006) == 20000
        assert d.value(0x6085) == round(2.0 * CPM)
        assert s["identities"][str(n)]["vendor_id"] == "0x00ACE402"
        assert s["identities"][str(n)]["serial"] == f"0x{0x1000 + n:08X}"
    # 5: 0x6066 is not in this drive: one warning line for the six, and bring-up went on.
    assert any("0x6066:0" in w and "21, 22, 23, 24, 25, 26" in w for w in s["warnings"])
    # 4: no TPDO2 frames once it was off (it sends every 100 ms while on: it did before).
    assert [d.counters.tpdos_sent[2] for d in group.drives] == tpdo2


def test_incremental_encoders_are_homed_first(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    group = foreign(encoder="incremental", start=(0.003, 0.004, 0.005, 0.006, 0.007, 0.008))
    b = external(table_config(homing="cia402"), platform, channel)
    try:
        b.connect()
        fb = b.enable()
        assert all(group.drive(n).homed for n in IDS)
        # Homing took each leg to the retracted end, where it now reads 0x607C = 150000.
        assert fb.stroke_m == pytest.approx((0.0,) * 6, abs=1e-5)
        follow(b, lambda t: tuple(0.03 * min(t, 1.0) for _ in IDS), 1.5)
        b.disable()
    finally:
        b.close()
    s = b.summary()
    assert s["fault"] is None and s["homed_s"] is not None
    assert any(e.startswith("homed node(s) 21, 22, 23, 24, 25, 26") for e in s["events"])
    for n in IDS:
        d = group.drive(n)
        assert d.value(0x607C) == OFF and d.value(0x6098) == 18 and d.value(0x6061) == 8
        assert d.stroke_m == pytest.approx(0.03, abs=0.5e-3)
        assert d.min_stroke_m >= 0.0


def test_an_unreferenced_encoder_is_never_enabled(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    # 1: an incremental encoder reads anything at power-up; taken as absolute it is refused,
    # naming the leg and the value, before anything is enabled.
    group = foreign(encoder="incremental", powerup_seed=7)
    b = external(table_config(), platform, channel)
    with pytest.raises(BackendError, match=r"can: leg \d \(node 2\d\) reports position -?\d+ counts = "
                       r"-?[\d.]+ mm of stroke, outside \[0, 190\] mm in its frame"):
        b.connect()
    b.close()
    assert all(d.state.name in ("SWITCH_ON_DISABLED", "NOT_READY_TO_SWITCH_ON") for d in group.drives)
    assert all(d.stroke_m == pytest.approx(s) for d, s in zip(group.drives, START, strict=True))


def test_legs_that_close_no_workspace_pose_are_refused(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    # Each leg inside its stroke, the six together a pose outside the workspace (one leg
    # out, five in: a table with one wrong offset looks like this).
    foreign(encoder="absolute", start=(0.18, 0.0, 0.0, 0.0, 0.0, 0.0))
    b = external(table_config(), platform, channel)
    with pytest.raises(BackendError, match=r"the drives report strokes \[180.0, 0.0, 0.0, 0.0, 0.0, "
                       r"0.0\] mm: (a pose outside the workspace|no pose closes)"):
        b.connect()
    b.close()


def test_a_drive_that_cannot_stop_by_itself_is_refused(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # 6: an EDS without a heartbeat consumer, an abort connection option or an RPDO time-out.
    eds = fd.EDS_PATH.read_text()
    for section in ("1016", "1016sub0", "1016sub1", "6007", "1400sub5"):
        eds = eds.replace(f"[{section}]", f"[removed{section}]")
    path = tmp_path / "unguarded.eds"
    path.write_text(eds)
    monkeypatch.setattr(fd, "EDS_PATH", path)
    foreign(encoder="absolute")
    b = external(table_config(), platform, channel)
    with pytest.raises(BackendError, match=r"node 21: no way to stop by itself if the master is lost"):
        b.connect()
    b.close()
    ok = external(table_config(extra="accept_unguarded_drives = true"), platform, channel)
    try:
        ok.connect()
        assert any("accepted without a way to stop" in w for w in ok.summary()["warnings"])
    finally:
        ok.close()


# -- 7: the state machine in seconds ----------------------------------------------------------
def test_a_slow_enable_at_200_hz_is_waited_for(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    # 1.2 s from SWITCHED ON to OPERATION ENABLED (a brake, commutation): 240 cycles at 200 Hz.
    foreign(encoder="absolute", enable_delay_s=1.2)
    b = external(table_config(), platform, channel, rate_hz=200.0)
    try:
        b.connect()
        t0 = time.monotonic()
        fb = b.enable()
        assert time.monotonic() - t0 >= 1.2
        assert fb.status == ("OPERATION ENABLED",) * 6
    finally:
        b.close()


def test_quick_stop_active_is_left_by_disable_voltage(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    group = foreign(encoder="absolute", enable_delay_s=0.0)
    b = external(table_config(), platform, channel)
    try:
        b.connect()
        # Someone left drive 23 in QUICK STOP ACTIVE (quick stop option 6 keeps it there).
        d = group.drive(23)
        poke = can.Bus(interface="virtual", channel=channel)
        try:
            actual = d.position_actual()
            for cw in (0x06, 0x07, 0x0F, 0x0F, 0x02):
                data = cw.to_bytes(2, "little") + actual.to_bytes(4, "little", signed=True)
                poke.send(can.Message(arbitration_id=0x200 + 23, is_extended_id=False, data=data))
                poke.send(can.Message(arbitration_id=0x080, is_extended_id=False, data=b""))
                time.sleep(0.05)
        finally:
            poke.shutdown()
        assert d.state.name == "QUICK_STOP_ACTIVE"
        fb = b.enable()
        assert fb.status == ("OPERATION ENABLED",) * 6
    finally:
        b.close()


# -- 8: a warning EMCY is counted, not a stop ----------------------------------------------------
def test_an_emcy_warning_mid_run_does_not_stop_the_drives(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    group = foreign(encoder="absolute", enable_delay_s=0.0, warn_after_syncs=30)
    b = external(table_config(), platform, channel)
    try:
        b.connect()
        b.enable()
        follow(b, lambda t: tuple(s + 0.01 * min(t, 1.0) for s in START), 2.5)
        s = b.summary()
        assert s["fault"] is None
        assert s["emcy_warnings"] == {str(n): 1 for n in IDS}
        assert all(v >= 40 for v in s["statusword_warning_ticks"].values())
        assert any("EMCY warning 0x8120 CAN in error passive mode" in e for e in s["events"])
        b.disable()
    finally:
        b.close()
    assert all(e[0] == 0x8120 for d in group.drives for e in d.emcys_sent[:1])


# -- 9, 10: who is on the bus ---------------------------------------------------------------------
def test_drives_at_other_ids_are_named_when_boot_ups_do_not_come(
        config: Config, platform: Platform, channel: str, foreign: Callable[..., ForeignDrives]) -> None:
    foreign(encoder="absolute")  # at 21..26; the config still says 1..6
    b = external(config.replace("can", bootup_timeout_s=0.5), platform, channel)
    poke = can.Bus(interface="virtual", channel=channel)
    # An adapter's error frame while the master waits (SocketCAN's class 0x020: no ACK).
    timer = threading.Timer(0.2, lambda: poke.send(can.Message(is_error_frame=True, arbitration_id=0x020,
                                                               dlc=8, data=bytes(8))))
    timer.start()
    with pytest.raises(BackendError) as err:
        b.connect()
    timer.join()
    poke.shutdown()
    b.close()
    text = str(err.value)
    assert "no boot-up from node(s) 1, 2, 3, 4, 5, 6 within 0.5 s" in text
    assert "heard node(s) 21, 22, 23, 24, 25, 26, not in [can] node_ids" in text
    assert "1 error frame(s): no ack 1" in text and "no ACK: nothing else on the bus acknowledges" in text
    assert b.summary()["error_frames"] == {"total": 1, "classes": {"no_ack": 1}}


def test_scan_and_probe_find_and_describe_the_drives(
        table_config: Callable[..., Config], channel: str, foreign: Callable[..., ForeignDrives],
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    group = foreign(encoder="absolute", start=START[:3], ids=IDS[:3])
    own = DriveGroup(can.Bus(interface="virtual", channel=channel), [4, 5], plant=LeadScrewPlant(2))
    own.start()
    try:
        assert main(["can", "scan", "--channel", channel, "--no-lss", "--listen", "1.2", "--json"]) == 0
        found = json.loads(capsys.readouterr().out)
        by_node = {f["node"]: f for f in found["nodes"]}
        assert sorted(by_node) == [4, 5, 21, 22, 23]
        assert by_node[21]["vendor_id"] == "0x00ACE402" and by_node[21]["own_drive"] == "false"
        assert by_node[4]["own_drive"] == "true" and by_node[4]["device_type"] == "0x00020192"
        assert "sdo" in by_node[22]["found_by"]
        table_config()
        assert main(["--config", str(tmp_path / "drives.toml"), "can", "probe", "--channel", channel,
                     "--node", "22", "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)[0]
        assert rep["leg"] == 2 and rep["reference"] == "in the stroke"
        assert rep["position_stroke_mm"] == pytest.approx(1000 * START[1], abs=0.01)
        rows = {o["key"]: o for o in rep["objects"]}
        assert rows["0x6066:0"]["action"] == "skip (optional, absent)"
        assert rows["0x60C2:1-2"]["planned"] == "20 x 10^-3"
        assert rows["0x6007:0"]["action"].startswith("write 3")
        assert "0x2000:0" not in rows
        # Read-only: nothing was written.
        assert group.drive(22).sdo_writes == []
    finally:
        own.stop()


# -- own and foreign drives on one bus -------------------------------------------------------------
def test_three_own_and_three_foreign_drives_on_one_bus(
        table_config: Callable[..., Config], platform: Platform, channel: str,
        foreign: Callable[..., ForeignDrives]) -> None:
    ids = [1, 2, 3, 24, 25, 26]
    group = foreign(ids=[24, 25, 26], encoder="absolute", start=START[3:], enable_delay_s=0.3)
    plant = LeadScrewPlant(3, initial_m=list(START[:3]))
    own = DriveGroup(can.Bus(interface="virtual", channel=channel), [1, 2, 3], plant=plant)
    own.start()
    b = external(table_config(ids=ids, own=(1, 2, 3)), platform, channel)
    try:
        b.connect()
        fb = b.enable()
        assert fb.stroke_m == pytest.approx(START, abs=2e-6)
        err = follow(b, lambda t: tuple(s + 0.02 * min(t, 1.0) for s in START), 2.0)
        assert err < 2.0
        b.disable()
        s = b.summary()
    finally:
        b.close()
        own.stop()
    assert s["fault"] is None
    assert s["identities"]["1"]["own_drive"] == "true" and s["identities"]["24"]["own_drive"] == "false"
    assert plant.positions_m() == pytest.approx([x + 0.02 for x in START[:3]], abs=0.5e-3)
    for n, x in zip([24, 25, 26], START[3:], strict=True):
        assert group.drive(n).stroke_m == pytest.approx(x + 0.02, abs=0.5e-3)
        assert group.drive(n).node_id_written is None
    # The own drives got their manufacturer objects; the foreign ones did not.
    assert own.drives[1].core.read(0x2003, 0) == 190_000


def test_a_dcf_per_leg_is_applied_before_the_plan(
        tmp_path: Path, platform: Platform, channel: str, foreign: Callable[..., ForeignDrives]) -> None:
    # A DCF: the drive's EDS with the values to write (ParameterValue), canopen's load_configuration.
    dcf = tmp_path / "leg.dcf"
    section = ("[6098]\nParameterName=Homing method\nObjectType=0x7\nDataType=0x0002\nAccessType=rw\n"
               "DefaultValue=0\n")
    dcf.write_text(fd.EDS_PATH.read_text().replace(section, section + "ParameterValue=35\n"))
    assert "ParameterValue=35" in dcf.read_text()
    text = drive_table().replace("node_id = 22\n", f'node_id = 22\ndcf = "{dcf}"\n')
    (tmp_path / "drives.toml").write_text(text)
    group = foreign(encoder="absolute", enable_delay_s=0.0)
    b = external(load_config(tmp_path / "drives.toml"), platform, channel)
    try:
        b.connect()
    finally:
        b.close()
    assert group.drive(22).value(0x6098) == 35 and group.drive(21).value(0x6098) == 0
    # The plan came after it: TPDO1 is the master's, whatever the DCF's PDO section said.
    assert group.drive(22).value(0x1A00, 0) == 2 and group.drive(22).value(0x1A00, 2) == 0x60640020
    missing = tmp_path / "none.toml"
    missing.write_text(drive_table().replace("node_id = 23\n", 'node_id = 23\ndcf = "nowhere.dcf"\n'))
    b = external(load_config(missing), platform, channel)
    with pytest.raises(BackendError, match=r"node 23: dcf nowhere.dcf: no such file"):
        b.connect()
    b.close()
