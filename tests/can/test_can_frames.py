"""The master's frames byte for byte (against the drive's shared vectors), the 402
decoding, error meanings and the worst-case bus budget."""

from __future__ import annotations

import pytest

from firmware_proto.vectors import VECTORS_PATH
from hil.canmaster import busload, frames
from hil.canmaster import objects as od


def _vector_frames() -> set[str]:
    """Every frame of the shared vector file, as 'ID B0 B1 ...' upper-case hex."""
    out = set()
    for raw in VECTORS_PATH.read_text().splitlines():
        words = raw.split("#", 1)[0].split()
        if words and words[0] in ("rx", "tx"):
            out.add(" ".join(w.upper().zfill(3 if i == 0 else 2) for i, w in enumerate(words[1:])))
    return out


# What the master sends, built here, and the same frames as the drive's vectors feed them in.
MASTER_FRAMES = [
    (frames.nmt(od.NMT_START, 2), "000 01 02"),
    (frames.nmt(od.NMT_START, 4), "000 01 04"),
    (frames.nmt(od.NMT_START, 0), "000 01 00"),
    (frames.nmt(od.NMT_STOP, 3), "000 02 03"),
    (frames.nmt(od.NMT_RESET_COMMUNICATION, 3), "000 82 03"),
    (frames.sync(), "080"),
    (frames.heartbeat(127, od.HB_OPERATIONAL), "77F 05"),
    (frames.rpdo1(2, od.CW_SHUTDOWN, 20000), "202 06 00 20 4E 00 00"),
    (frames.rpdo1(2, od.CW_SWITCH_ON, 20000), "202 07 00 20 4E 00 00"),
    (frames.rpdo1(2, od.CW_ENABLE_OPERATION, 20000), "202 0F 00 20 4E 00 00"),
    (frames.rpdo1(2, od.CW_ENABLE_OPERATION, 21000), "202 0F 00 08 52 00 00"),
    (frames.rpdo1(2, od.CW_FAULT_RESET, 20000), "202 80 00 20 4E 00 00"),
    (frames.rpdo1(2, od.CW_SHUTDOWN, 0), "202 06 00 00 00 00 00"),
]


@pytest.mark.parametrize(("frame", "text"), MASTER_FRAMES, ids=[t for _, t in MASTER_FRAMES])
def test_master_frames_match_the_shared_vectors(frame: frames.CanFrame, text: str) -> None:
    assert str(frame) == text
    assert text in _vector_frames()  # the drive's own tests feed it exactly these bytes


def test_rpdo_bytes_for_negative_and_extreme_targets() -> None:
    assert frames.rpdo1(6, od.CW_QUICK_STOP, -1).data == bytes.fromhex("0200ffffffff")
    assert frames.rpdo1(1, 0x000F, 2**31 - 1).data == bytes.fromhex("0f00ffffff7f")
    assert frames.rpdo1(127, 0, -(2**31)).data == bytes.fromhex("000000000080")
    assert frames.rpdo1(1, 0, 0).cob_id == 0x201 and frames.rpdo1(127, 0, 0).cob_id == 0x27F
    with pytest.raises(ValueError):
        frames.rpdo1(1, 0, 2**31)
    with pytest.raises(ValueError):
        frames.rpdo1(0, 0, 0)
    with pytest.raises(ValueError):
        frames.heartbeat(128, 5)


@pytest.mark.parametrize(("data", "sw", "pos", "state"), [
    ("31 02 20 4E 00 00", 0x0231, 20000, od.State402.READY_TO_SWITCH_ON),
    ("33 02 20 4E 00 00", 0x0233, 20000, od.State402.SWITCHED_ON),
    ("37 12 20 4E 00 00", 0x1237, 20000, od.State402.OPERATION_ENABLED),
    ("37 12 08 52 00 00", 0x1237, 21000, od.State402.OPERATION_ENABLED),
    ("1F 22 20 4E 00 00", 0x221F, 20000, od.State402.FAULT_REACTION_ACTIVE),
    ("18 22 20 4E 00 00", 0x2218, 20000, od.State402.FAULT),
    ("70 02 20 4E 00 00", 0x0270, 20000, od.State402.SWITCH_ON_DISABLED),
    ("70 02 08 00 00", None, None, None),  # the remapped 5-byte TPDO is not ours
])
def test_tpdo_parsing_from_the_vectors(data: str, sw: int | None, pos: int | None,
                                       state: od.State402 | None) -> None:
    raw = bytes.fromhex(data)
    if sw is None:
        with pytest.raises(ValueError):
            frames.parse_tpdo1(raw)
        return
    t = frames.parse_tpdo1(raw)
    assert (t.statusword, t.position_counts) == (sw, pos)
    assert od.decode_statusword(t.statusword) is state


def test_statusword_table() -> None:
    # CiA 402-2: values with the mask bits only, plus don't-care bits set.
    table = {0x0000: "NOT_READY_TO_SWITCH_ON", 0x0040: "SWITCH_ON_DISABLED", 0x0060: "SWITCH_ON_DISABLED",
             0x0021: "READY_TO_SWITCH_ON", 0x0023: "SWITCHED_ON", 0x0027: "OPERATION_ENABLED",
             0x0007: "QUICK_STOP_ACTIVE", 0x000F: "FAULT_REACTION_ACTIVE", 0x002F: "FAULT_REACTION_ACTIVE",
             0x0008: "FAULT", 0x0028: "FAULT", 0x1637: "OPERATION_ENABLED"}
    for sw, name in table.items():
        assert od.decode_statusword(sw).name == name, hex(sw)
    assert od.is_fault(0x0008) and od.is_fault(0x000F) and not od.is_fault(0x0027)


def test_emcy_from_the_vectors_and_meanings() -> None:
    e = frames.parse_emcy(bytes.fromhex("1186210100000000"))
    assert (e.code, e.error_register, e.manufacturer) == (0x8611, 0x21, bytes([1, 0, 0, 0, 0]))
    assert od.error_meaning(e.code, e.manufacturer) == "following error: setpoint jump larger than the window"
    hb = frames.parse_emcy(bytes.fromhex("3081117F00000000"))
    assert od.error_meaning(hb.code, hb.manufacturer) == ("life guard or heartbeat error: no heartbeat "
                                                          "from node 127")
    assert od.error_meaning(0x8210) == "PDO not processed due to length error"
    assert od.error_meaning(0x4310) == "temperature (code 0x4310)"
    assert od.error_meaning(0x3211) == "voltage (code 0x3211)"
    with pytest.raises(ValueError):
        frames.parse_emcy(b"\x11\x86\x21")


def test_interpolation_period_objects() -> None:
    assert od.interpolation_period(0.010) == (100, -4)  # finest index that fits: 100 x 100 us
    assert od.interpolation_period(0.020) == (200, -4)
    assert od.interpolation_period(0.004) == (40, -4)
    assert od.interpolation_period(1 / 480) == (208, -5)  # 2.08 ms against 2.0833
    assert od.interpolation_period(0.0005) == (50, -5)
    with pytest.raises(ValueError):
        od.interpolation_period(30.0)


def test_frame_bits_with_stuffing() -> None:
    assert busload.frame_bits(0) == 55
    assert busload.frame_bits(1) == 65
    assert busload.frame_bits(6) == 115
    assert busload.frame_bits(8) == 135
    assert busload.cycle_bits() == 1435  # SYNC + 6 RPDO(6 B) + 6 TPDO(6 B)
    with pytest.raises(ValueError):
        busload.frame_bits(9)


@pytest.mark.parametrize(("rate", "load"), [(50.0, 0.0763), (250.0, 0.3633), (500.0, 0.72205)])
def test_budget_at_1_mbit(rate: float, load: float) -> None:
    b = busload.budget(rate, 1_000_000, heartbeat_period_s=0.1)
    # 7 heartbeats (six drives and the master) of 65 bits every 100 ms.
    assert b.heartbeat_bits_per_s == pytest.approx(7 * 65 / 0.1)
    assert b.load == pytest.approx(load)
    assert b.ok is (load <= 0.70)
    assert b.max_rate_hz == pytest.approx((0.7e6 - 4550) / 1435)  # about 485 Hz


def test_budget_line_has_the_numbers() -> None:
    line = busload.budget(500.0, 1_000_000).line()
    assert "500 Hz" in line and "72.2 %" in line and "1000 kbit/s" in line and "1435 bit/cycle" in line
    assert "70 %" in line and "485 Hz" in line and "\n" not in line
    slow = busload.budget(50.0, 125_000)
    assert slow.load == pytest.approx((50 * 1435 + 4550) / 125_000)
    assert slow.max_rate_hz == pytest.approx((0.7 * 125_000 - 4550) / 1435)
