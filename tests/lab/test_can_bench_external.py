"""The CAN bench's external drives: ``stewart-hil servos`` in its own process over
udp_multicast in a private network namespace, the master in a child beside it. A short
run at a low rate: the plumbing works and every figure is there (never how fast)."""

from __future__ import annotations

import os

import pytest

from hil.config import Config
from lab.bench import canmaster as bench
from lab.bench import canmaster_external as benchext


def _netns_or_skip() -> None:
    why = benchext.problem()
    if why is not None:
        pytest.skip(why)


# As in test_can_transports.py: the drives stand for hardware of their own, above the busy
# loops a test may share the host with (root may raise them; the namespace needs root).
_DRIVES_NICE = -10 if os.geteuid() == 0 else 0


@pytest.mark.netns
def test_an_external_run_measures_master_and_drives(config: Config) -> None:
    _netns_or_skip()
    r = benchext.external_run(config, 50.0, seconds=1.0, drives_nice=_DRIVES_NICE)
    assert r["ticks"] > 0, r
    assert set(r["split"]) == {f"{k}_us" for k in bench.SPLIT_KEYS}
    assert r["master_cpu_per_tick_us"] > 0 and r["drives_cpu_per_tick_us"] > 0
    # The drives ran in a process of their own: its report came back, and it heard no echo
    # of itself (six drives' frames each delivered once, by the group).
    rep = r["drives_report"]
    assert rep is not None and rep["send_errors"] == 0
    assert 0 < rep["frames_in"] <= r["master_frames_sent_total"]
    assert r["clean"] == (r["fault"] is None and r["overruns"] == 0)


@pytest.mark.netns
def test_an_external_profile_covers_both_processes(config: Config) -> None:
    _netns_or_skip()
    r = benchext.external_run(config, 50.0, seconds=1.0, profile=True,
                              drives_nice=_DRIVES_NICE)
    assert r["ticks"] > 0, r
    # The run's cycle receives itself: one master thread, no notifier beside it.
    assert list(r["master"]) == ["cycle"]
    assert "virtual-drives" in r["drives"]
    rows = r["drives"]["virtual-drives"]
    assert rows and all(row["own_us_per_tick"] >= 0 for row in rows)
    # Sorted by own time, as the bench reads them.
    own = [row["own_us_per_tick"] for row in rows]
    assert own == sorted(own, reverse=True)
