"""The shared frame vectors, replayed on the Python side of the binding."""

from __future__ import annotations

import pytest

from firmware_proto import frames, vectors
from firmware_proto.frames import Frame

CASES = vectors.load()


def test_vector_file_has_every_service() -> None:
    names = {c.name for c in CASES}
    assert {"boot_and_identity", "sdo_aborts", "nmt_and_heartbeat", "csp_enable_and_follow",
            "stale_target_at_enable_faults", "heartbeat_consumer", "bad_frames",
            "rpdo_timeout", "abort_connection_quick_stop", "quick_stop_ramp"} <= names
    sent = [f for c in CASES for s in c.steps for f in s.sent]
    kinds = {f.cob_id & 0x780 for f in sent}
    assert {0x080, 0x180, 0x580, 0x700} <= kinds  # EMCY, TPDO, SDO, heartbeat


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_vector_case(case: vectors.Case) -> None:
    assert vectors.replay(case) == []


def test_replay_detects_a_wrong_byte() -> None:
    case = vectors.parse("case x\ninit 5 1\ntx 705 01\n")[0]
    assert vectors.replay(case) != []


def _rx_frames() -> list[Frame]:
    return [s.frame for c in CASES for s in c.steps if s.frame is not None]


def test_builders_match_vector_bytes() -> None:
    rx = _rx_frames()
    assert frames.sdo_upload(5, 0x1000, 0) in rx
    assert frames.sdo_download(1, 0x1017, 0, 100, 2) in rx
    assert frames.sdo_download(1, 0x1016, 1, (0x7F << 16) | 200, 4) in rx
    assert frames.nmt(frames.NMT_START, 2) in rx
    assert frames.nmt(frames.NMT_RESET_COMMUNICATION, 3) in rx
    assert frames.rpdo1(2, 0x0F, 21000) in rx
    assert frames.sync() in rx
    assert frames.heartbeat(0x7F, 0x05) in rx


def test_parsers_match_vector_bytes() -> None:
    sent = [f for c in CASES for s in c.steps for f in s.sent]
    emcy = next(f for f in sent if f.cob_id == 0x082 and f.data[0] == 0x11)
    assert frames.parse_emcy(emcy.data) == (0x8611, 0x21, bytes([3, 0, 0, 0, 0]))  # at enable
    tpdo = next(f for f in sent if f.cob_id == 0x182 and f.data[:2] == b"\x37\x12")
    assert frames.parse_tpdo1(tpdo.data) == (0x1237, 20000)
    abort = next(f for f in sent if f.data[:4] == bytes([0x80, 0x34, 0x12, 0x00]))
    assert frames.sdo_abort_code(abort) == 0x06020000
    assert frames.sdo_abort_code(tpdo) is None


def test_expedited_size_is_checked() -> None:
    with pytest.raises(ValueError):
        frames.sdo_download(1, 0x6040, 0, 0, 3)
