"""Six virtual drives in-process on one bus, stepped in lockstep or on a clock."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator, Sequence

import can
import numpy as np
import pytest

from firmware_proto import DriveGroup, LeadScrewPlant, Plant, State402, frames, parse_nodes
from firmware_proto.plant import ActuatorSpec

NODES = [1, 2, 3, 4, 5, 6]
DT = 0.001
CYCLE = 10  # ms per SYNC, the default interpolation period


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"fw-group-{uuid.uuid4().hex}"
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


def _recv_all(bus: can.BusABC) -> list[can.Message]:
    return list(iter(lambda: bus.recv(0), None))


def _cycle(group: DriveGroup, master: can.BusABC, cw: int, targets: Sequence[int]) -> list[can.Message]:
    for n, t in zip(NODES, targets, strict=True):
        f = frames.rpdo1(n, cw, t)
        master.send(can.Message(arbitration_id=f.cob_id, data=f.data, is_extended_id=False))
    master.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
    out: list[can.Message] = []
    for _ in range(CYCLE):
        group.step(DT)
        out += _recv_all(master)
    return out


def _tpdos(msgs: list[can.Message]) -> dict[int, tuple[int, int]]:
    return {m.arbitration_id - 0x180: frames.parse_tpdo1(bytes(m.data))
            for m in msgs if 0x181 <= m.arbitration_id <= 0x186}


def _enable(group: DriveGroup, master: can.BusABC, start: list[int]) -> None:
    master.send(can.Message(arbitration_id=0, data=frames.nmt(frames.NMT_START, 0).data,
                            is_extended_id=False))
    for cw in (0x06, 0x07, 0x0F):
        tp = _tpdos(_cycle(group, master, cw, start))
    assert {n: sw & 0x6F for n, (sw, _) in tp.items()} == {n: 0x27 for n in NODES}


def test_boot_up_of_six(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drives_bus, master = buses
    DriveGroup(drives_bus, NODES)
    boot = [(m.arbitration_id, bytes(m.data)) for m in _recv_all(master)]
    assert boot == [(0x700 + n, b"\x00") for n in NODES]


def test_six_axes_follow_a_synchronous_ramp(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drives_bus, master = buses
    start_m = [0.02, 0.04, 0.06, 0.08, 0.10, 0.12]
    plant = LeadScrewPlant(6, initial_m=start_m)
    group = DriveGroup(drives_bus, NODES, plant=plant)
    _recv_all(master)
    start = [round(p * 1e6) for p in start_m]
    _enable(group, master, start)
    targets = list(start)
    for _ in range(50):  # 0.5 s at 0.08 m/s
        targets = [t + 800 for t in targets]
        tp = _tpdos(_cycle(group, master, 0x0F, targets))
        assert all(sw & 0x6F == 0x27 for sw, _ in tp.values())
    for _ in range(20):
        tp = _tpdos(_cycle(group, master, 0x0F, targets))
    for i, n in enumerate(NODES):
        assert abs(tp[n][1] - targets[i]) < 50
        assert abs(plant.positions_m()[i] - targets[i] / 1e6) < 5e-5


def test_stale_target_at_enable_faults_every_axis(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drives_bus, master = buses
    plant = LeadScrewPlant(6, initial_m=[0.02] * 6)
    group = DriveGroup(drives_bus, NODES, plant=plant)
    master.send(can.Message(arbitration_id=0, data=b"\x01\x00", is_extended_id=False))
    msgs: list[can.Message] = []
    for cw in (0x06, 0x07, 0x0F):
        msgs += _cycle(group, master, cw, [0] * 6)  # 20 000 counts away
    emcy = [frames.parse_emcy(bytes(m.data)) for m in msgs if 0x81 <= m.arbitration_id <= 0x86]
    assert [e[0] for e in emcy] == [0x8611] * 6
    assert all(d.state == State402.FAULT for d in group.drives.values())
    assert plant.positions_m() == [0.02] * 6


class RecordingPlant:
    """A stand-in for the twin: records what the servos are told."""

    def __init__(self) -> None:
        self.targets: list[float | None] = [None] * 6
        self.steps = 0

    @property
    def n_axes(self) -> int:
        return 6

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        self.targets = list(positions_m)

    def step(self, dt_s: float) -> None:
        self.steps += 1

    def positions_m(self) -> list[float]:
        return [0.095] * 6

    def forces_n(self) -> list[float]:
        return [0.0] * 6


def test_any_plant_fits_the_seam(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drives_bus, master = buses
    plant = RecordingPlant()
    assert isinstance(plant, Plant)
    group = DriveGroup(drives_bus, NODES, plant=plant)
    group.step(DT)
    assert plant.targets == [None] * 6  # not enabled: no pulses
    _enable(group, master, [95000] * 6)
    for _ in range(25):
        group.step(DT)
    assert plant.targets == [pytest.approx(0.095)] * 6  # 1.5 ms pulse = mid stroke
    assert plant.steps > 25


class LoadedPlant(RecordingPlant):
    """Records every cycle's targets; each axis carries its own load."""

    def __init__(self, servo_input: str) -> None:
        super().__init__()
        self.servo_input = servo_input
        self.history: list[list[float | None]] = []

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        super().set_targets(positions_m)
        self.history.append(list(positions_m))

    def forces_n(self) -> list[float]:
        return [10.0 * (i + 1) for i in range(6)]


def _ramp_through(plant: LoadedPlant, buses: tuple[can.BusABC, can.BusABC]) -> DriveGroup:
    drives_bus, master = buses
    group = DriveGroup(drives_bus, NODES, plant=plant)
    _enable(group, master, [95000] * 6)
    plant.history.clear()
    for k in range(1, 11):  # 0.1 m/s: 1 mm per 10 ms SYNC period
        _cycle(group, master, 0x0F, [95000 + 1000 * k] * 6)
    return group


def test_plant_takes_the_pulse_or_the_demand(buses: tuple[can.BusABC, can.BusABC]) -> None:
    # The default: the 50 Hz frame's pulse, a staircase that steps once per 20 ms.
    pulse = LoadedPlant("pulse")
    _ramp_through(pulse, buses)
    seen = np.array([h[0] for h in pulse.history], dtype=np.float64)
    # 100 ms of ramp: five frames, each a step (and no more than one step per frame).
    assert 4 <= np.count_nonzero(np.diff(seen)) <= len(seen) / 20 + 1
    # "demand": the drive's interpolated demand every cycle, the same mapping (1 um steps).
    channel = f"fw-group-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as a, \
            can.Bus(interface="virtual", channel=channel) as b:
        demand = LoadedPlant("demand")
        group = _ramp_through(demand, (a, b))
        seen = np.array([h[0] for h in demand.history], dtype=np.float64)
        assert np.all(np.diff(seen)[:-1] > 0)  # moves every cycle of the ramp
        assert np.abs(np.diff(seen)).max() <= 1000 / CYCLE / 1e6 + 1e-9
        drive = group.drives[1]
        assert seen[-1] == pytest.approx(drive.core.demand_counts / 1e6, abs=1e-9)
        # Loads go the other way: every drive read its own axis's.
        assert group.loads_n() == {n: 10.0 * i for i, n in enumerate(NODES, 1)}
        assert drive.report()["peak_load_n"] == 10.0 and drive.report()["state"] == "OPERATION_ENABLED"
    with pytest.raises(ValueError, match="servo_input"):
        DriveGroup(buses[0], NODES, plant=LoadedPlant("step"))


def test_lead_screw_plant_limits() -> None:
    spec = ActuatorSpec()
    p = LeadScrewPlant(2, initial_m=[0.0, 0.1])
    p.set_targets([0.5, None])
    for _ in range(2500):
        p.step(0.001)
    assert p.positions_m()[0] == pytest.approx(spec.stroke_m)  # end stop
    assert p.positions_m()[1] == 0.1  # unpowered: the screw holds
    q = LeadScrewPlant(1)
    q.set_targets([0.19])
    q.step(0.5)
    assert q.positions_m()[0] == pytest.approx(0.05)  # 0.1 m/s speed limit
    q.set_loads_n([300.0])  # beyond 250 N: stalls, never back-driven
    q.step(0.5)
    assert q.positions_m()[0] == pytest.approx(0.05)
    q.set_loads_n([125.0])
    q.step(0.1)
    assert q.positions_m()[0] == pytest.approx(0.055)  # half speed at half load
    assert q.forces_n() == [125.0]


def test_wall_clock_thread(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drives_bus, master = buses
    group = DriveGroup(drives_bus, [1, 2])
    _recv_all(master)
    with group:
        master.send(can.Message(arbitration_id=0x601, data=frames.sdo_upload(1, 0x1000, 0).data,
                                is_extended_id=False))
        reply = master.recv(1.0)
        assert reply is not None and reply.arbitration_id == 0x581
        assert bytes(reply.data[4:]) == b"\x92\x01\x02\x00"
        with pytest.raises(RuntimeError):
            group.step(DT)
        beats: list[can.Message] = []
        deadline = time.monotonic() + 1.5  # heartbeats every 1000 ms
        while time.monotonic() < deadline:
            m = master.recv(0.1)
            if m is not None and m.arbitration_id in (0x701, 0x702):
                beats.append(m)
    assert {m.arbitration_id for m in beats} == {0x701, 0x702}


class SlowPlant(RecordingPlant):
    """A plant that takes longer per step than the drives' tick (a loaded host)."""

    def step(self, dt_s: float) -> None:
        super().step(dt_s)
        time.sleep(0.003)


def test_frames_are_answered_while_the_plant_is_slower_than_the_tick(
        buses: tuple[can.BusABC, can.BusABC]) -> None:
    # With every tick's work longer than the tick, the thread used to run tick after
    # tick and never read the bus: a SYNC went unanswered until the master faulted.
    drives_bus, master = buses
    plant = SlowPlant()
    group = DriveGroup(drives_bus, [1, 2], plant=plant)
    _recv_all(master)
    with group:
        time.sleep(0.05)  # behind from the start
        for _ in range(5):
            master.send(can.Message(arbitration_id=0x601, data=frames.sdo_upload(1, 0x1000, 0).data,
                                    is_extended_id=False))
            reply = None
            deadline = time.monotonic() + 2.0
            while reply is None and time.monotonic() < deadline:
                m = master.recv(0.1)
                if m is not None and m.arbitration_id == 0x581:
                    reply = m
            assert reply is not None and bytes(reply.data[4:]) == b"\x92\x01\x02\x00"
    assert plant.steps > 10  # time went on all the while
    assert group.slowest_advance[0] >= 0.003  # and the slow ticks are on record
    assert group.slowest_advance[2] >= 0.003  # in the plant's share


class ClockPlant(RecordingPlant):
    """Every leg moves at SPEED_M_S for as long as the plant is stepped: its position tells
    how much time the drives' thread has given it."""

    SPEED_M_S = 0.1

    def __init__(self) -> None:
        super().__init__()
        self.t_s = 0.0

    def step(self, dt_s: float) -> None:
        super().step(dt_s)
        self.t_s += dt_s

    def positions_m(self) -> list[float]:
        return [0.01 + self.SPEED_M_S * self.t_s] * 6


def _answer(sniffer: can.BusABC) -> tuple[float, int]:
    """The stamp of a SYNC the master has just sent (as the bus stamped it) and the
    position node 1's TPDO answers it with."""
    stamp = None
    pos = None
    deadline = time.monotonic() + 2.0
    while (stamp is None or pos is None) and time.monotonic() < deadline:
        m = sniffer.recv(0.1)
        if m is not None and m.arbitration_id == 0x080:
            stamp = m.timestamp
        elif m is not None and m.arbitration_id == 0x181 and stamp is not None:
            pos = frames.parse_tpdo1(bytes(m.data))[1]
    assert stamp is not None and pos is not None
    return stamp, pos


def test_a_sync_after_the_thread_was_held_is_answered_as_of_its_time(
        buses: tuple[can.BusABC, can.BusABC]) -> None:
    # The host (or the GIL) holding the drives' thread must not hold the legs: a real
    # drive's loop runs on. A SYNC that came during the hold used to be answered with
    # the position from before it: a leg at 0.1 m/s read 2 mm behind after 20 ms.
    drives_bus, master = buses
    sniffer = can.Bus(interface="virtual", channel=drives_bus.channel_id)  # type: ignore[attr-defined]
    plant = ClockPlant()
    group = DriveGroup(drives_bus, [1], plant=plant)
    sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
    try:
        with group:
            master.send(can.Message(arbitration_id=0, data=frames.nmt(frames.NMT_START, 0).data,
                                    is_extended_id=False))
            time.sleep(0.05)
            _recv_all(sniffer)
            master.send(sync)
            s1, p1 = _answer(sniffer)
            with group.locked():  # the drives' thread held, as by the host
                time.sleep(0.02)
                master.send(sync)
                time.sleep(0.01)
            s2, p2 = _answer(sniffer)
    finally:
        sniffer.shutdown()
    moved_ms = (p2 - p1) / (ClockPlant.SPEED_M_S * 1000.0)  # 1 count = 1 um
    assert moved_ms == pytest.approx((s2 - s1) * 1000.0, abs=4.0)
    assert group.caught_up >= 1


def test_parse_nodes() -> None:
    assert parse_nodes("1-6") == NODES
    assert parse_nodes("2-4,6") == [2, 3, 4, 6]
    for bad in ("", "0-3", "5-2", "1,1", "a", "1-200"):
        with pytest.raises(ValueError):
            parse_nodes(bad)
