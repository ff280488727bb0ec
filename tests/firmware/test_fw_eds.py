"""drive.eds is the C table: generated from it, and read back by canopen."""

from __future__ import annotations

from pathlib import Path

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from firmware_proto import eds, od_table
from firmware_proto.binding import DriveCore


def test_shipped_eds_is_generated_from_the_table() -> None:
    assert eds.EDS_PATH.read_text() == eds.render(od_table())


def test_check_mode_reports_a_drifted_file(tmp_path: Path) -> None:
    bad = tmp_path / "drive.eds"
    bad.write_text(eds.EDS_PATH.read_text().replace("DefaultValue=0x20192", "DefaultValue=0x20191"))
    assert eds.main(["--check", str(bad)]) == 1
    assert eds.main(["--check", str(eds.EDS_PATH)]) == 0


def _var(od: canopen.ObjectDictionary, index: int, sub: int) -> ODVariable:
    obj = od[index]
    if isinstance(obj, ODRecord | ODArray):
        v = obj[sub]
        assert isinstance(v, ODVariable)
        return v
    assert isinstance(obj, ODVariable) and sub == 0
    return obj


def test_canopen_reads_the_eds_like_the_table() -> None:
    node = 7
    od = canopen.import_od(str(eds.EDS_PATH), node_id=node)
    table = od_table()
    core = DriveCore(node)
    assert {e.index for e in table} <= set(od)
    for e in table:
        v = _var(od, e.index, e.sub)
        assert v.data_type == e.data_type, hex(e.index)
        assert v.access_type == e.access, hex(e.index)
        want = e.default + (node if e.node_relative else 0)
        assert v.default == want, (hex(e.index), e.sub)
        assert bool(v.pdo_mappable) == (e.pdo_rx or e.pdo_tx)
        if e.access in ("ro", "const", "rw") and e.index not in (0x1018, 0x6041):
            # The running drive starts at the defaults the EDS announces.
            raw = core.read(e.index, e.sub)
            size = {1: 8, 2: 8, 3: 16, 4: 32, 5: 8, 6: 16, 7: 32}[e.data_type]
            assert raw == want & ((1 << size) - 1), (hex(e.index), e.sub)


def test_identity_in_eds() -> None:
    od = canopen.import_od(str(eds.EDS_PATH), node_id=1)
    assert od.device_information.product_number == 0x53480001
    assert od.device_information.nr_of_RXPDO == 1
    assert _var(od, 0x1000, 0).default == 0x00020192


def test_loaded_library_is_not_older_than_the_c_sources() -> None:
    from firmware_proto import _lib

    lib_path = Path(_lib.load()._name)
    sources = [p for p in (lib_path.parent / "core").glob("**/*.[ch]")]
    sources += [p for p in lib_path.parent.parent.glob("core/**/*.[ch]")]  # build/ layout
    if not sources:
        return  # a non-editable install ships no C sources to compare with
    newest = max(p.stat().st_mtime for p in sources)
    assert lib_path.stat().st_mtime >= newest, f"{lib_path} is stale: reinstall or make host"
