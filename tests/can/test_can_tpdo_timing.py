"""A late TPDO on the wall clock is judged by when it was on the bus, not by when the
master's thread got to see it: a master that fell behind does not blame drives that
answered in time; a TPDO late but before the next SYNC is data; answers to an earlier
SYNC never pass for fresh; a drive silent for three SYNCs stops all six.

10 Hz with a TPDO timeout of half a period, so every margin here is tens of ms."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import can
import pytest

from hil.canmaster import objects as od
from hil.canmaster.backend import CanBackend
from hil.config import Config
from hil.errors import BackendError, DriveFault
from hil.testing.injectors import DriveBusTap, first
from tests.can.conftest import hold

START = (0.05,) * 6
RATE_HZ = 10.0  # period 100 ms; the TPDOs are due within 50 ms, the grace runs to 100 ms


@pytest.fixture
def slow_config(config: Config) -> Config:
    # A wider following-error window, so 10 Hz is allowed at top leg speed.
    # Feedback may be older than the 100 ms default here: one period is 100 ms.
    can_cfg = dataclasses.replace(config.can, tpdo_timeout_periods=0.5, following_error_window_m=0.02,
                                  feedback_max_age_s=0.5)
    return dataclasses.replace(config, can=can_cfg)


def _enabled(make: Callable[..., CanBackend], cfg: Config, **options: Any) -> CanBackend:
    b = make(cfg, start_stroke_m=START, clock="wall", rate_hz=RATE_HZ, **options)
    b.connect()
    b.enable()
    hold(b, START, 2)
    return b


def test_master_behind_but_tpdos_on_time_is_no_fault(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    b = _enabled(backend_factory, slow_config)
    assert b.network is not None
    armed = [True]

    def stall(can_id: int, data: bytearray, timestamp: float) -> None:
        # The receiving thread stops for 70 ms right after node 1's TPDO: nodes 2-6 are on
        # the bus in time but handed over after the 50 ms the master waits.
        if armed[0]:
            armed[0] = False
            time.sleep(0.07)

    b.network.subscribe(od.COB_TPDO1 + 1, stall)
    hold(b, START, 3)
    cycle = b.summary()
    assert cycle["tpdo_wait_ran_out_on_time"] == 1
    assert cycle["tpdo_late"] == 0 and cycle["tpdo_missing"] == 0
    assert b.summary()["fault"] is None


def _tap(make: Callable[..., CanBackend], cfg: Config) -> tuple[CanBackend, DriveBusTap]:
    box: list[DriveBusTap] = []

    def wrap(bus: can.BusABC) -> Any:
        box.append(DriveBusTap(bus))
        return box[0]

    return _enabled(make, cfg, drive_bus_wrap=wrap), box[0]


def test_a_tpdo_after_the_wait_but_before_the_next_sync_is_data(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    # Node 3 answers one SYNC 70 ms late: past the 50 ms the master waits, before the next
    # SYNC (100 ms). Not a fault (it was: "TPDO1 late"), counted, the run goes on.
    b, tap = _tap(backend_factory, slow_config)
    tap.delay_s = 0.07
    tap.late = first(1, lambda m: m.arbitration_id == od.COB_TPDO1 + 3)
    hold(b, START, 3)
    s = b.summary()
    assert tap.delayed == 1 and s["fault"] is None
    assert s["tpdo_late"] == 1 and s["tpdo_missing"] == 0
    assert b.read(0.0).stroke_m == pytest.approx(START, abs=1e-5)


def test_answers_handed_over_after_the_next_sync_are_late_data_not_fresh(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    # With canopen's notifier receiving (as in bring-up, enable and shutdown): a thread of
    # its own, which the cycle does not wait for past the period.
    b = _enabled(backend_factory, slow_config)
    assert b.network is not None
    b._receive_in_cycle(False)
    armed = [True]
    seen: list[tuple[float, ...]] = []

    def stall(can_id: int, data: bytearray, timestamp: float) -> None:
        # The receiving thread stops for 130 ms after node 1's TPDO: nodes 2-6 answered in
        # time but are handed over only after the next SYNC went out.
        if armed[0]:
            armed[0] = False
            time.sleep(0.13)

    b.network.subscribe(od.COB_TPDO1 + 1, stall)
    for k in range(3):
        hold(b, START, 1, t0=k * 0.1)
        seen.append(b.read(0.0).stroke_m)
    s = b.summary()
    assert s["fault"] is None
    # The stalled tick had no fresh reading of nodes 2-6 (nan, not the last one as new) ...
    assert sum(1 for row in seen for v in row if v != v) == 5
    # ... and their answers, stamped before the next SYNC, counted as late answers, not misses.
    assert s["tpdo_late"] == 5 and s["tpdo_missing"] == 0
    assert s["tpdo_watch"] == {str(n): {"missed": 0, "late": 1, "longest_run": 0} for n in range(2, 7)}


def test_a_drive_silent_for_three_syncs_stops_all(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    b, tap = _tap(backend_factory, slow_config)
    tap.drop = lambda m: m.arbitration_id == od.COB_TPDO1 + 3
    hold(b, START, 3)  # three SYNCs without node 3: stale, the cycle goes on
    assert b.read(0.0).stroke_m[2] != b.read(0.0).stroke_m[2]  # nan
    with pytest.raises(DriveFault) as err:
        hold(b, START, 1)
    assert (err.value.node, err.value.code) == (3, 0x8250)
    assert "TPDO1 missing 3 SYNCs in a row (limit [can] tpdo_miss_cycles = 3)" in err.value.meaning


def test_a_cycle_held_in_its_own_receiving_takes_the_answers_on_the_bus_as_on_time(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    # The run's cycle receives its answers itself: held 130 ms after node 1's TPDO (past the
    # wait and the period), it then takes nodes 2-6 from the bus, stamped in the wait: fresh
    # answers to their SYNC, not late and never the next SYNC's.
    b = _enabled(backend_factory, slow_config)
    assert b.network is not None and b.cycle is not None and b.cycle.receiving_here
    armed = [True]

    def stall(can_id: int, data: bytearray, timestamp: float) -> None:
        if armed[0]:
            armed[0] = False
            time.sleep(0.13)

    b.network.subscribe(od.COB_TPDO1 + 1, stall)
    seen = []
    for k in range(3):
        hold(b, START, 1, t0=k * 0.1)
        seen.append(b.read(0.0).stroke_m)
    s = b.summary()
    assert s["fault"] is None and not armed[0]
    assert all(v == v for row in seen for v in row)  # no stale leg: every answer was in time
    assert s["tpdo_late"] == 0 and s["tpdo_missing"] == 0 and s["tpdo_duplicates"] == 0


def _tapped(make: Callable[..., CanBackend], cfg: Config) -> tuple[CanBackend, DriveBusTap]:
    """Connected, not enabled: the tap is in place before the first SYNC."""
    box: list[DriveBusTap] = []

    def wrap(bus: can.BusABC) -> Any:
        box.append(DriveBusTap(bus))
        return box[0]

    b = make(cfg, start_stroke_m=START, clock="wall", rate_hz=RATE_HZ, drive_bus_wrap=wrap)
    b.connect()
    return b, box[0]


def test_a_drive_yet_to_answer_at_enable_is_stale_not_a_stop(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    # Node 4's answers to the first two SYNCs are lost (the host held at enable, seen beside
    # two busy loops: it had stopped at once, "no TPDO1 at all yet"). The walk waits for it.
    b, tap = _tapped(backend_factory, slow_config)
    tap.drop = first(2, lambda m: m.arbitration_id == od.COB_TPDO1 + 4)
    b.enable()
    hold(b, START, 2)
    s = b.summary()
    assert tap.dropped == 2 and s["fault"] is None
    assert s["tpdo_watch"]["4"]["missed"] == 2 and s["tpdo_watch"]["4"]["longest_run"] == 2
    assert b.read(0.0).stroke_m == pytest.approx(START, abs=1e-5)


def test_a_drive_that_never_answers_stops_enable_after_three_syncs(
        backend_factory: Callable[..., CanBackend], slow_config: Config) -> None:
    b, tap = _tapped(backend_factory, slow_config)
    tap.drop = lambda m: m.arbitration_id == od.COB_TPDO1 + 2
    with pytest.raises(BackendError) as err:
        b.enable()
    assert str(err.value).startswith("can: during enable: node 2: fault 0x8250 (TPDO1 missing 3 SYNCs "
                                     "in a row (limit [can] tpdo_miss_cycles = 3), at SYNC 4")
    assert b.summary()["tpdo_watch"]["2"]["missed"] == 3
