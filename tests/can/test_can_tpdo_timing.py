"""A late TPDO on the wall clock is judged by when it was on the bus, not by when the
master's thread got to see it: a master that fell behind does not blame drives that
answered in time, and a drive that answered late is still caught.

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
from hil.errors import DriveFault
from hil.reliability.injectors import DriveBusTap, first
from tests.can.conftest import hold

START = (0.05,) * 6
RATE_HZ = 10.0  # period 100 ms; the TPDOs are due within 50 ms, the grace runs to 100 ms


@pytest.fixture
def slow_config(config: Config) -> Config:
    # A wider following-error window, so 10 Hz is allowed at top leg speed.
    can_cfg = dataclasses.replace(config.can, tpdo_timeout_periods=0.5, following_error_window_m=0.02)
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


@pytest.mark.parametrize(("delay_s", "words"), [(0.07, "late: sent after 50.0 ms"),
                                                (0.25, "not within 50.0 ms")])
def test_drive_that_answers_late_is_a_fault(
        backend_factory: Callable[..., CanBackend], slow_config: Config,
        delay_s: float, words: str) -> None:
    box: list[DriveBusTap] = []

    def wrap(bus: can.BusABC) -> Any:
        box.append(DriveBusTap(bus))
        return box[0]

    b = _enabled(backend_factory, slow_config, drive_bus_wrap=wrap)
    box[0].delay_s = delay_s
    box[0].late = first(1, lambda m: m.arbitration_id == od.COB_TPDO1 + 3)
    with pytest.raises(DriveFault) as err:
        hold(b, START, 3)
    assert (err.value.node, err.value.code) == (3, 0x8250)
    assert words in err.value.meaning and "node(s) 3" in err.value.meaning
    assert box[0].delayed == 1
