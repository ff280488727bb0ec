"""Every fault path, injected into six virtual drives in lockstep: each ends the run with
the node, the code and its meaning, after all six drives were quick-stopped."""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

from firmware_proto import LeadScrewPlant, State402
from hil.backends.base import BackendOptions
from hil.canmaster.backend import CanBackend
from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_FAULT, DriveFault
from hil.geometry import Platform
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner
from hil.testing.injectors import DriveBusTap, first
from hil.testing.runs import only_pdo_timeouts
from tests.can.conftest import hold, ramp
from trajectories import library

START = (0.05,) * 6


def _lossy() -> tuple[list[DriveBusTap], Callable[[can.BusABC], Any]]:
    box: list[DriveBusTap] = []

    def wrap(bus: can.BusABC) -> Any:
        box.append(DriveBusTap(bus))
        return box[0]

    return box, wrap


def _enabled(make: Callable[..., CanBackend], **options: Any) -> CanBackend:
    b = make(start_stroke_m=START, **options)
    b.connect()
    b.enable()
    hold(b, START, 3)
    return b


def _assert_all_quick_stopped(b: CanBackend, except_faulted: int | None = None) -> None:
    for n, d in b.group.drives.items():
        if n == except_faulted:
            assert d.state is State402.FAULT
        else:
            assert d.state is State402.QUICK_STOP_ACTIVE, (n, d.state)


def test_drive_that_stops_answering(backend_factory: Callable[..., CanBackend]) -> None:
    box, wrap = _lossy()
    b = _enabled(backend_factory, drive_bus_wrap=wrap)
    box[0].drop = lambda m: (m.arbitration_id & 0x7F) == 4  # node 4 falls silent
    hold(b, START, 3)  # stale for three ticks: leg 4 has no reading, the others do
    fb = b.read(0.0)
    assert fb.stroke_m[3] != fb.stroke_m[3] and fb.extra["stale_legs"] == 1
    assert fb.stroke_m[:3] == pytest.approx(START[:3], abs=1e-5)
    with pytest.raises(DriveFault) as err:
        hold(b, START, 1)
    f = err.value
    assert (f.node, f.code) == (4, 0x8250)
    assert f.meaning.startswith("TPDO1 missing 3 SYNCs in a row") and "node(s) 4 silent" in f.meaning
    _assert_all_quick_stopped(b)  # node 4 still hears the master: it stops too
    b.disable()
    assert b.summary()["fault"] == {"node": 4, "code": "0x8250", "meaning": f.meaning}


def test_one_dropped_tpdo_is_one_stale_tick(backend_factory: Callable[..., CanBackend]) -> None:
    box, wrap = _lossy()
    b = _enabled(backend_factory, drive_bus_wrap=wrap)
    box[0].drop = first(1, lambda m: m.arbitration_id == 0x183)
    hold(b, START, 1)
    assert b.read(0.0).extra["stale_legs"] == 1
    hold(b, START, 5, t0=0.02)
    s = b.summary()
    assert s["fault"] is None and s["tpdo_missing"] == 1
    assert s["tpdo_watch"] == {"3": {"missed": 1, "late": 0, "longest_run": 1}}
    assert b.read(0.0).extra["stale_legs"] == 0


def test_a_drive_missing_too_often_trips_its_leaky_counter(
        backend_factory: Callable[..., CanBackend]) -> None:
    # Every other answer of node 5 lost: never three in a row, but +3 a miss, -1 an answer
    # climbs 2 per two SYNCs to the limit of 10.
    box, wrap = _lossy()
    b = _enabled(backend_factory, drive_bus_wrap=wrap)
    count = [0]

    def every_other(m: can.Message) -> bool:
        if m.arbitration_id != 0x185:
            return False
        count[0] += 1
        return count[0] % 2 == 1

    box[0].drop = every_other
    with pytest.raises(DriveFault) as err:
        hold(b, START, 20)
    assert (err.value.node, err.value.code) == (5, 0x8250)
    assert "leaky counter 11 >= 10" in err.value.meaning and "5 missed in all" in err.value.meaning


def test_feedback_older_than_its_bound_stops_all(backend_factory: Callable[..., CanBackend],
                                                 config: Config) -> None:
    # With more misses allowed in a row, the age of the newest reading is the bound: 100 ms
    # at 50 Hz is the fifth SYNC without an answer, stopped at the sixth.
    cfg = config.replace("can", tpdo_miss_cycles=20, tpdo_leak_limit=1000)
    box, wrap = _lossy()
    b = _enabled(lambda **kw: backend_factory(cfg, **kw), drive_bus_wrap=wrap)
    box[0].drop = lambda m: m.arbitration_id == 0x182
    hold(b, START, 5)
    with pytest.raises(DriveFault) as err:
        hold(b, START, 1)
    assert (err.value.node, err.value.code) == (2, 0x8250)
    assert "newest feedback 120 ms old (limit [can] feedback_max_age_s = 100 ms)" in err.value.meaning


def test_emcy_from_a_drive(backend_factory: Callable[..., CanBackend], channel: str) -> None:
    b = _enabled(backend_factory)
    other = can.Bus(interface="virtual", channel=channel)
    try:
        # Drive 2 reports an over-temperature (0x4310, error register bit 3).
        other.send(can.Message(arbitration_id=0x082, data=bytes([0x10, 0x43, 0x09, 0, 0, 0, 0, 0]),
                               is_extended_id=False))
        with pytest.raises(DriveFault) as err:
            hold(b, START, 1)
    finally:
        other.shutdown()
    assert (err.value.node, err.value.code) == (2, 0x4310)
    assert err.value.meaning == "EMCY: temperature (code 0x4310)"
    assert str(err.value) == "node 2: fault 0x4310 (EMCY: temperature (code 0x4310))"
    _assert_all_quick_stopped(b)


def _stalled_plant(leg: int) -> LeadScrewPlant:
    plant = LeadScrewPlant(6, initial_m=list(START))
    loads = [0.0] * 6
    loads[leg] = 400.0  # more than the servo's stall force: this leg cannot extend
    plant.set_loads_n(loads)
    return plant


def test_following_error(backend_factory: Callable[..., CanBackend]) -> None:
    b = _enabled(backend_factory, plant=_stalled_plant(4))
    with pytest.raises(DriveFault) as err:
        ramp(b, START, 0.08, 50)
    f = err.value
    assert (f.node, f.code) == (5, 0x8611)
    assert f.meaning == "EMCY: following error: position outside the window too long"
    _assert_all_quick_stopped(b, except_faulted=5)
    assert b.group.drives[5].core.read(0x603F) == 0x8611
    b.disable()
    states = [d.state for d in b.group.drives.values()]
    assert states.count(State402.SWITCH_ON_DISABLED) == 5 and states[4] is State402.FAULT


def test_statusword_fault_without_its_emcy(backend_factory: Callable[..., CanBackend]) -> None:
    box, wrap = _lossy()
    b = _enabled(backend_factory, plant=_stalled_plant(1), drive_bus_wrap=wrap)
    box[0].drop = lambda m: m.arbitration_id == 0x082  # the EMCY is lost on the way
    with pytest.raises(DriveFault) as err:
        ramp(b, START, 0.08, 50)
    assert (err.value.node, err.value.code) == (2, 0x8611)
    assert "no EMCY received" in err.value.meaning and "bit 13" in err.value.meaning


def test_lost_heartbeat(backend_factory: Callable[..., CanBackend]) -> None:
    box, wrap = _lossy()
    b = _enabled(backend_factory, drive_bus_wrap=wrap)
    box[0].drop = lambda m: m.arbitration_id == 0x706
    with pytest.raises(DriveFault) as err:
        hold(b, START, 40)  # 0.8 s; the timeout is 0.35 s
    f = err.value
    assert (f.node, f.code) == (6, 0x8130)
    assert f.meaning.startswith("heartbeat lost: none for ") and "(timeout 350 ms)" in f.meaning
    _assert_all_quick_stopped(b)


def test_node_leaving_operational(backend_factory: Callable[..., CanBackend], channel: str) -> None:
    b = _enabled(backend_factory)
    other = can.Bus(interface="virtual", channel=channel)
    try:
        other.send(can.Message(arbitration_id=0x000, data=bytes([0x80, 3]), is_extended_id=False))
        with pytest.raises(DriveFault) as err:
            hold(b, START, 10)
    finally:
        other.shutdown()
    f = err.value
    # Node 3 went PRE-OPERATIONAL: its PDOs stop; whichever shows first is reported for node 3.
    assert f.node == 3 and f.code in (0x8100, 0x8250)


def test_master_gone_the_drives_stop_by_themselves(backend_factory: Callable[..., CanBackend]) -> None:
    b = _enabled(backend_factory)
    t = ramp(b, START, 0.05, 10)
    group = b.group
    # The master dies here: no more heartbeat, SYNC or RPDO. Only the drives' time goes on.
    steps = 0
    while any(d.state is not State402.FAULT for d in group.drives.values()):
        group.step(0.001)
        steps += 1
        assert steps < 1000, [d.state for d in group.drives.values()]
    # The RPDO time-out the master set at bring-up (200 ms after the last RPDO, one period of
    # which the ramp's last cycle already stepped) comes before the heartbeat consumer's 350 ms.
    assert 170 <= steps <= 210
    stopped = group.plant.positions_m()
    for _ in range(500):
        group.step(0.001)
    for d in group.drives.values():
        assert d.core.read(0x603F) == 0x8250  # RPDO time-out: the master went quiet
        assert d.core.pulse_ns == 0  # servo unpowered; the self-locking screw holds
    assert group.plant.positions_m() == stopped  # nothing moves after the stop
    assert t > 0


def test_garbage_and_stray_frames_do_not_disturb(backend_factory: Callable[..., CanBackend],
                                                 channel: str) -> None:
    b = _enabled(backend_factory)
    rng = random.Random(7)
    stray = can.Bus(interface="virtual", channel=channel)
    meaningful = {0x000, 0x080} | {base + n for base in (0x80, 0x180, 0x200, 0x580, 0x600, 0x700)
                                   for n in range(1, 8)} | {0x77F}
    sent = 0
    t = 0.0
    try:
        for _ in range(60):
            for _ in range(5):
                kind = rng.random()
                if kind < 0.5:  # unrelated ids, any length
                    cob = rng.choice([c for c in range(0x7FF) if c not in meaningful][:1500])
                    msg = can.Message(arbitration_id=cob, data=rng.randbytes(rng.randint(0, 8)),
                                      is_extended_id=False)
                elif kind < 0.7:  # 29-bit ids that alias ours
                    msg = can.Message(arbitration_id=rng.choice([0x181, 0x082, 0x701, 0x201]),
                                      data=rng.randbytes(6), is_extended_id=True)
                elif kind < 0.8:  # remote requests on the drives' ids
                    msg = can.Message(arbitration_id=0x180 + rng.randint(1, 6), is_remote_frame=True,
                                      is_extended_id=False)
                else:  # ours and the drives' ids with a wrong length
                    base = rng.choice([0x80, 0x180, 0x580, 0x700])
                    bad = {0x80: [0, 3, 7], 0x180: [0, 2, 5, 8], 0x580: [0, 4, 7], 0x700: [0, 2, 8]}[base]
                    msg = can.Message(arbitration_id=base + rng.randint(1, 6),
                                      data=rng.randbytes(rng.choice(bad)), is_extended_id=False)
                stray.send(msg)
                sent += 1
            t = hold(b, START, 1, t)
    finally:
        stray.shutdown()
    s = b.summary()
    assert s["fault"] is None and s["tpdo_missing"] == 0
    assert s["malformed_dropped"] > 0
    assert all(d.state is State402.OPERATION_ENABLED for d in b.group.drives.values())
    b.disable()


def test_fault_through_the_run_loop(config: Config, platform: Platform, channel: str) -> None:
    b = CanBackend(config, platform, BackendOptions({"channel": channel, "clock": "sim"}),
                   plant=_stalled_plant(2))
    traj = library.build("test2", config, platform)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=50.0)

    result = Runner(config, platform, b, SteppedClock(), source, clock_name="sim").run()
    s = result.summary
    assert result.exit_code == EXIT_FAULT
    assert s["faults"][0].startswith("node 3: fault 0x8611 (EMCY: following error")
    # What reads the summary compares the record's fields (hil.testing.runs), not its text.
    assert s["fault_records"][0] == {"kind": "drive", "node": 3, "code": 0x8611, "text": s["faults"][0],
                                     "link": None}
    assert not only_pdo_timeouts(s["fault_records"])
    assert s["backend_summary"]["fault"]["node"] == 3
    assert any("quick stop of all drives" in e for e in s["backend_summary"]["events"])
    assert s["exit_code"] == EXIT_FAULT and s["ticks"] > 0


def test_a_drive_missing_the_last_sync_of_enable_still_gives_a_start_pose(
        backend_factory: Callable[..., CanBackend]) -> None:
    # The legs are held still at enable: one node's missing last answer leaves its answer a tick
    # before as its position, so the run has a start pose (it had none: "FK did not converge").
    box, wrap = _lossy()
    b = backend_factory(start_stroke_m=START, drive_bus_wrap=wrap)
    b.connect()
    # Drop node 2's TPDO from the 8th on: the last of the 3 transitions and 5 hold cycles.
    count = [0]

    def eighth(m: can.Message) -> bool:
        if m.arbitration_id != 0x182:
            return False
        count[0] += 1
        return count[0] == 8

    box[0].drop = eighth
    fb = b.enable()
    assert b.cycle is not None and b.cycle.stale == {2}
    assert fb.stroke_m == pytest.approx(START, abs=1e-5) and fb.extra["stale_legs"] == 0
