"""The drive table and the bring-up plan as pure functions: units, the config's one-line
refusals, what the plan writes to which drive and in what order, EMCY classes, bus options."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.canmaster import objects as od
from hil.canmaster.bringup import leg_plan
from hil.canmaster.bus import ErrorFrames, bitrate_note, parse_can_opts, resolve_settings
from hil.canmaster.canconfig import CanConfig
from hil.canmaster.plan import Identity, Kind, Policy, configuration_steps, interpolation_for
from hil.canmaster.units import OWN_UNITS, LegUnits
from hil.cli import main
from hil.config import Config, load_config
from hil.errors import EXIT_USAGE, ConfigError, InputError

FOREIGN = Identity(0x00020192, 0x00ACE402, 0x00001402, 0x00020003, 0x1015)
OWN = Identity(0x00020192, od.OWN_VENDOR_ID, od.OWN_PRODUCT_CODE, 0x00010000, 0x53480001)


def table(ids: list[int] | None = None, **entry: object) -> str:
    ids = ids or [21, 22, 23, 24, 25, 26]
    lines = ["[can]", f"node_ids = {ids}"]
    for n in ids:
        lines += ["[[can.drive]]", f"node_id = {n}"]
        lines += [f"{k} = {v!r}".replace("'", '"') for k, v in entry.items()]
    return "\n".join(lines) + "\n"


def config_of(tmp_path: Path, text: str) -> Config:
    p = tmp_path / "drives.toml"
    p.write_text(text)
    return load_config(p)


# -- units ------------------------------------------------------------------------------------
@given(cpm=st.floats(1e3, 1e8), pol=st.sampled_from([1, -1]), off=st.integers(-2**30, 2**30),
       stroke=st.floats(0.0, 0.19))
def test_counts_and_strokes_round_trip(cpm: float, pol: int, off: int, stroke: float) -> None:
    u = LegUnits(cpm, pol, off)
    c = u.counts(stroke)
    assert abs(u.stroke_m(c) - stroke) <= 0.5 / cpm + 1e-12  # within half a count
    assert u.counts(u.stroke_m(c)) == c
    lo, hi = u.span(0.0, 0.19)
    assert lo <= c <= hi or not 0.0 <= stroke <= 0.19
    # Extending the leg moves the count the way the polarity says.
    assert (u.counts(stroke + 0.001) - c) * pol > 0


def test_own_units_are_one_count_per_micrometre() -> None:
    assert OWN_UNITS.counts(0.19) == 190_000 and OWN_UNITS.span(0.0, 0.19) == (0, 190_000)
    inv = LegUnits(819200.0, -1, 150_000)
    assert inv.counts(0.0) == 150_000 and inv.counts(0.1) == 150_000 - 81_920
    assert inv.span(0.0, 0.19) == (150_000 - 155_648, 150_000)  # polarity -1 swaps the ends
    assert inv.distance(0.005) == 4096


# -- the table in the config ---------------------------------------------------------------------
def test_a_full_table_loads(tmp_path: Path) -> None:
    cfg = config_of(tmp_path, table(counts_per_m=819200, polarity=-1, offset_counts=150000,
                                    homing="cia402", homing_method=18))
    assert len(cfg.can.drive) == 6 and cfg.can.units_of(3) == LegUnits(819200.0, -1, 150000)
    assert cfg.can.drive[0].homing == "cia402" and cfg.can.drive[0].homing_method == 18
    # No table: the project's drives.
    assert Config().can.units_of(0) == OWN_UNITS


@pytest.mark.parametrize(("text", "needle"), [
    (table()[: table().index("[[can.drive]]\nnode_id = 26")], "[[can.drive]]: 5 tables; needs six"),
    (table(counts_per_m=0), "[[can.drive]] number 1: can.drive.counts_per_m = 0.0: must be > 0"),
    (table(counts_per_m=-4096), "can.drive.counts_per_m = -4096.0: must be > 0"),
    (table(polarity=2), "can.drive.polarity = 2: must be +1 or -1"),
    (table(polarity=0), "can.drive.polarity = 0: must be +1 or -1"),
    (table(homing="index"), "can.drive.homing = 'index': must be one of 'absolute', 'cia402'"),
    (table(homing="cia402"), "can.drive.homing_method = 0: must be set (0x6098"),
    (table(colour="red"), "[can.drive] unknown key 'colour'"),
    (table(ids=[21, 22, 23, 24, 25, 21]), "can.node_ids = (21, 22, 23, 24, 25, 21): must be distinct"),
    ("[can]\n" + table().split("\n", 2)[2], "[[can.drive]] number 1: node_id 21, but can.node_ids gives "
                                            "leg 1 node 1"),
])
def test_bad_tables_are_one_line_errors(tmp_path: Path, text: str, needle: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ConfigError) as err:
        config_of(tmp_path, text)
    assert needle in str(err.value) and "\n" not in str(err.value)
    # On the command line: exit 2, one line, nothing run.
    assert main(["--config", str(tmp_path / "drives.toml"), "run", "test2", "--backend", "can",
                 "--clock", "sim", "--quiet"]) == EXIT_USAGE
    err_text = capsys.readouterr().err
    assert needle in err_text and err_text.count("\n") == 1


def test_duplicate_node_in_the_table_itself(tmp_path: Path) -> None:
    text = table().replace("node_id = 26", "node_id = 25")
    with pytest.raises(ConfigError, match=r"node_id 25 appears twice"):
        config_of(tmp_path, text)


# -- the plan ----------------------------------------------------------------------------------
def _plan(config: Config, identity: Identity, leg: int = 0, period_s: float = 0.02) -> list:  # type: ignore[type-arg]
    return configuration_steps(leg_plan(config, leg, period_s), identity)


def test_manufacturer_objects_go_only_to_this_projects_drive(tmp_path: Path) -> None:
    cfg = config_of(tmp_path, table(counts_per_m=819200, polarity=-1, offset_counts=150000))
    for ident, want in ((FOREIGN, set()), (OWN, {0x2000, 0x2001, 0x2002, 0x2003})):
        touched = {s.index for s in _plan(cfg, ident) if 0x2000 <= s.index < 0x6000}
        assert touched == want


def test_pdo_parameters_are_written_while_the_pdo_is_not_valid(config: Config) -> None:
    steps = _plan(config, OWN)
    for comm in (od.RPDO1_COMM, od.TPDO1_COMM):
        keyed = [(i, s) for i, s in enumerate(steps) if s.index in (comm, comm + 0x200)]
        first, last = keyed[0][1], keyed[-1][1]
        assert first.kind is Kind.INVALIDATE and (first.index, first.sub) == (comm, 1)
        assert last.kind is Kind.WRITE and (last.index, last.sub, last.value) == (
            comm, 1, (od.COB_RPDO1 if comm == od.RPDO1_COMM else od.COB_TPDO1) + 1)
        # Transmission type, inhibit time, event timer and mapping: all in between.
        subs = {(s.index, s.sub) for _, s in keyed[1:-1]}
        assert (comm, 2) in subs and (comm, 5) in subs
    assert any((s.index, s.sub) == (od.TPDO1_COMM, 3) for s in steps)
    # The unused PDOs are switched off, optionally (a drive may not have them).
    off = [s for s in steps if s.kind is Kind.INVALIDATE and s.policy is Policy.OPTIONAL]
    assert sorted(s.index for s in off) == [0x1401, 0x1402, 0x1403, 0x1801, 0x1802, 0x1803]


def test_values_are_in_the_drive_units(tmp_path: Path) -> None:
    cfg = config_of(tmp_path, table(counts_per_m=819200, polarity=-1, offset_counts=150000,
                                    homing="cia402", homing_method=18))
    by_key = {(s.index, s.sub): s.value for s in _plan(cfg, FOREIGN)}
    assert by_key[(od.SOFTWARE_LIMIT, 1)] == 150000 - round(0.19 * 819200)
    assert by_key[(od.SOFTWARE_LIMIT, 2)] == 150000
    assert by_key[(od.FOLLOWING_ERROR_WINDOW, 0)] == 4096  # 5 mm
    assert by_key[(od.HOME_OFFSET, 0)] == 150000  # the count at stroke 0
    assert by_key[(od.HOMING_SPEEDS, 1)] == round(0.01 * 819200)
    assert by_key[(od.QUICK_STOP_DECELERATION, 0)] == round(2.0 * 819200)
    assert by_key[(od.MODES_OF_OPERATION, 0)] == od.MODE_HOMING
    assert by_key[(od.RPDO1_COMM, 5)] == 200  # 5 periods at 50 Hz, at least 2 x max_stall_s
    assert by_key[(od.ABORT_CONNECTION, 0)] == 3


def test_optional_and_required_objects() -> None:
    steps = {(s.index, s.sub): s.policy for s in _plan(Config(), FOREIGN)}
    for key in ((0x6066, 0), (0x607D, 1), (0x605A, 0), (0x1016, 1), (0x6007, 0), (0x1400, 5),
                (0x6085, 0), (0x1029, 1), (0x1006, 0), (0x60C2, 1)):
        assert steps[key] is Policy.OPTIONAL, key
    for key in ((0x1017, 0), (0x6060, 0), (0x1600, 1), (0x1A00, 2)):
        assert steps[key] is Policy.REQUIRED, key


@pytest.mark.parametrize(("period_s", "want"), [
    (0.02, (20, -3)), (0.005, (5, -3)), (0.001, (1, -3)), (0.1, (100, -3)),
    (1 / 300, (33, -4)),  # 3.33 ms is no whole number of ms: the finest index that fits
    (0.5, (50, -2)),
])
def test_interpolation_period_whole_ms_at_minus_3(period_s: float, want: tuple[int, int]) -> None:
    assert interpolation_for(period_s) == want


# -- EMCY classes -------------------------------------------------------------------------------
@pytest.mark.parametrize(("code", "register", "fault"), [
    (0x8120, 0x11, False),  # error passive, communication + generic: a warning
    (0x8110, 0x10, False),
    (0x8140, 0x11, False),
    (0x8120, 0x31, True),  # ... but with a device-profile error active too
    (0x4310, 0x09, True),  # temperature
    (0x8611, 0x21, True),  # following error
    (0x8130, 0x11, True),  # heartbeat lost: the drive stopped
    (0x8250, 0x11, True),
    (0x2310, 0x00, False),  # nothing active: a notice
    (0x0000, 0x00, False),
])
def test_emcy_fault_or_warning(code: int, register: int, fault: bool) -> None:
    assert od.emcy_is_fault(code, register) is fault


def test_quick_stop_active_is_left_by_disable_voltage() -> None:
    assert od.TOWARDS_ENABLED[od.State402.QUICK_STOP_ACTIVE] == od.CW_DISABLE_VOLTAGE


# -- python-can settings --------------------------------------------------------------------------
def test_config_file_keys_are_kept_when_the_interface_matches() -> None:
    pc = {"interface": "pcan", "channel": "PCAN_USBBUS1", "device_id": 7, "bitrate": 500000}
    s = resolve_settings(CanConfig(), {"interface": "pcan"}, pc)
    assert s.kwargs()["device_id"] == 7 and s.channel == "PCAN_USBBUS1"
    # Another interface given: those keys are the other interface's.
    s = resolve_settings(CanConfig(), {"interface": "kvaser"}, pc)
    assert "device_id" not in s.kwargs()


def test_can_opts_reach_the_bus() -> None:
    opts = parse_can_opts(["receive_own_messages=true", "preserve_timestamps = false"])
    s = resolve_settings(CanConfig(), {"channel": "opts-test", "can_opts": opts}, {})
    assert s.kwargs()["receive_own_messages"] is True and s.kwargs()["preserve_timestamps"] is False
    bus = can.Bus(**s.kwargs())
    try:
        assert bus.receive_own_messages is True  # type: ignore[attr-defined]
    finally:
        bus.shutdown()
    for bad in ("noequals", "=1", "two words=1"):
        with pytest.raises(InputError, match="must be KEY=VALUE"):
            parse_can_opts([bad])
    with pytest.raises(InputError, match="use --bitrate"):
        resolve_settings(CanConfig(), {"can_opts": {"bitrate": "5"}}, {})


def test_a_bitrate_on_socketcan_is_said_not_applied() -> None:
    s = resolve_settings(CanConfig(), {"interface": "socketcan", "channel": "vcan-none",
                                       "bitrate": 500000}, {})
    note = bitrate_note(s)
    assert note is not None and "not applied by python-can" in note
    assert "ip link set vcan-none type can bitrate 500000" in note
    assert bitrate_note(resolve_settings(CanConfig(), {"interface": "socketcan", "channel": "x"}, {})) is None


def test_error_frames_are_classified() -> None:
    e = ErrorFrames()
    e.add(can.Message(is_error_frame=True, arbitration_id=0x020))
    e.add(can.Message(is_error_frame=True, arbitration_id=0x040 | 0x004))
    assert e.total == 2 and e.no_ack
    assert e.as_dict() == {"total": 2, "classes": {"bus_off": 1, "controller": 1, "no_ack": 1}}


@pytest.mark.parametrize(("rate_hz", "periods", "want_ms"), [
    (50.0, 5.0, 200), (10.0, 5.0, 500), (400.0, 5.0, 200),  # never under 2 x max_stall_s (0.1 s)
    (50.0, 20.0, 400), (50.0, 0.0, 0),
])
def test_the_drives_rpdo_timeout_waits_out_what_the_master_rides_through(
        rate_hz: float, periods: float, want_ms: int) -> None:
    from hil.canmaster.bringup import rpdo_timeout_ms

    cfg = Config().replace("can", rpdo_timeout_periods=periods)
    assert rpdo_timeout_ms(cfg, 1.0 / rate_hz) == want_ms
