"""A master this project did not write: the canopen package drives a virtual drive."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator

import can
import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from firmware_proto import DriveGroup, LeadScrewPlant, Nmt, State402, eds

NODE = 3
START_M = 0.050


@pytest.fixture
def rig() -> Iterator[tuple[canopen.BaseNode402, canopen.Network, DriveGroup]]:
    channel = f"fw-interop-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    group = DriveGroup(drive_bus, nodes=[NODE], plant=LeadScrewPlant(1, initial_m=[START_M]))
    group.start(tick_s=0.001)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    node = canopen.BaseNode402(NODE, str(eds.EDS_PATH))
    network.add_node(node)
    try:
        yield node, network, group
    finally:
        network.sync.stop()
        for pdo in node.rpdo.values():
            pdo.stop()
        network.disconnect()
        group.stop()
        drive_bus.shutdown()


def _bring_up(node: canopen.BaseNode402, network: canopen.Network) -> int:
    node.nmt.state = "PRE-OPERATIONAL"
    node.setup_402_state_machine()  # reads the PDO configuration over SDO
    node.op_mode = "CYCLIC SYNCHRONOUS POSITION"
    assert node.sdo[0x6061].raw == 8  # op_mode's setter only logs failures
    actual = node.sdo[0x6064].raw
    node.rpdo[1]["Target position"].raw = actual  # target = actual before enabling
    node.rpdo[1]["Controlword"].raw = 0
    network.sync.start(0.005)
    node.rpdo[1].start(0.005)
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.05)
    node.state = "OPERATION ENABLED"
    return int(actual)


def test_identity_and_abort_codes(rig: tuple[canopen.BaseNode402, canopen.Network, DriveGroup]) -> None:
    node, _, _ = rig
    assert node.sdo[0x1000].raw == 0x00020192
    assert node.sdo[0x1018][2].raw == 0x53480001
    assert node.sdo[0x1018][3].raw == 0x00010000
    assert node.sdo[0x1018][4].raw == 0x53480000 + NODE
    assert node.sdo[0x6502].raw & 0x80
    bad = {
        (0x1234, 0, "up"): 0x06020000,
        (0x1018, 9, "up"): 0x06090011,
        (0x2101, 0, "up"): 0x06010001,
        (0x6041, 0, b"\x00\x00"): 0x06010002,
        (0x1017, 0, b"\x01\x00\x00\x00"): 0x06070012,
        (0x6065, 0, b"\x0a\x00\x00\x00"): 0x06090032,
        (0x6060, 0, b"\x07"): 0x06090030,
        (0x1400, 3, "up"): 0x06090011,  # CiA 301: no inhibit time / reserved sub in an RPDO
        (0x1400, 4, "up"): 0x06090011,
        (0x6007, 0, b"\x04\x00"): 0x06090030,
        (0x6085, 0, b"\x00\x00\x00\x00"): 0x06090032,
        (0x1029, 1, b"\x03"): 0x06090031,
    }
    for (index, sub, what), code in bad.items():
        with pytest.raises(SdoAbortedError) as err:
            if what == "up":
                node.sdo.upload(index, sub)
            else:
                assert isinstance(what, bytes)
                node.sdo.download(index, sub, what)
        assert err.value.code == code, f"0x{index:04X}:{sub}"


def test_base_node_402_enables_csp_and_setpoints_are_followed(
    rig: tuple[canopen.BaseNode402, canopen.Network, DriveGroup],
) -> None:
    node, _, group = rig
    actual = _bring_up(node, rig[1])
    assert abs(actual - START_M * 1e6) <= 1
    assert node.state == "OPERATION ENABLED"
    assert node.statusword & 0x1000  # CSP: following the command
    target = actual
    for _ in range(60):  # 0.3 s at 5 ms: +0.5 mm per cycle = 0.1 m/s
        target += 500
        node.rpdo[1]["Target position"].raw = target
        time.sleep(0.005)
    time.sleep(0.25)
    node.tpdo[1].wait_for_reception(0.1)
    got = node.tpdo[1]["Position actual value"].raw
    assert abs(got - target) < 300, (got, target)
    assert abs(group.plant.positions_m()[0] - target / 1e6) < 0.0005
    assert group.drives[NODE].state == State402.OPERATION_ENABLED


def test_jump_faults_with_emcy_and_resets(
    rig: tuple[canopen.BaseNode402, canopen.Network, DriveGroup],
) -> None:
    node, _, group = rig
    actual = _bring_up(node, rig[1])
    node.emcy.reset()
    node.rpdo[1]["Target position"].raw = actual + 20000
    err = node.emcy.wait(0x8611, timeout=1.0)
    assert err is not None and err.register == 0x21
    node.rpdo[1]["Target position"].raw = actual
    time.sleep(0.05)
    assert node.state == "FAULT"
    assert abs(group.plant.positions_m()[0] - START_M) < 1e-4  # no lunge
    node.rpdo[1]["Controlword"].raw = 0x00
    time.sleep(0.03)
    node.rpdo[1]["Controlword"].raw = 0x80  # reset_from_fault() is unreliable
    time.sleep(0.05)
    assert node.state == "SWITCH ON DISABLED"
    assert node.sdo[0x603F].raw == 0


def test_drive_faults_when_master_heartbeat_stops(
    rig: tuple[canopen.BaseNode402, canopen.Network, DriveGroup],
) -> None:
    node, network, _ = rig
    _bring_up(node, network)
    node.sdo[0x1016][1].raw = (0x7F << 16) | 100
    beat = network.send_periodic(0x77F, b"\x05", 0.02)
    time.sleep(0.3)
    assert node.state == "OPERATION ENABLED"
    beat.stop()
    err = node.emcy.wait(0x8130, timeout=1.0)
    assert err is not None
    time.sleep(0.05)
    assert node.state == "FAULT"


def test_drive_stops_then_faults_when_the_rpdos_stop(
    rig: tuple[canopen.BaseNode402, canopen.Network, DriveGroup],
) -> None:
    """What the project's master sets at bring-up (RPDO time-out, 0x6007 = 3 quick stop,
    0x6085, 0x1029:1 = 0), set by another master that then goes quiet."""
    node, network, group = rig
    node.sdo[0x1400][5].raw = 200  # ms; wide, so a loaded machine's wall clock does not trip it
    node.sdo[0x6007].raw = 3
    node.sdo[0x6085].raw = 2_000_000  # um/s^2
    node.sdo[0x1029][1].raw = 0
    _bring_up(node, network)
    node.emcy.reset()
    time.sleep(0.3)
    assert group.drives[NODE].state == State402.OPERATION_ENABLED  # RPDOs every 5 ms
    node.rpdo[1].stop()
    err = node.emcy.wait(0x8250, timeout=1.0)
    assert err is not None and err.register == 0x11
    end = time.monotonic() + 2.0
    while group.drives[NODE].state != State402.FAULT and time.monotonic() < end:
        time.sleep(0.01)
    assert group.drives[NODE].state == State402.FAULT
    assert group.drives[NODE].core.nmt_state == Nmt.PRE_OPERATIONAL
    assert node.sdo[0x603F].raw == 0x8250
    assert len([e for e in node.emcy.log if e.code == 0x8250]) == 1
