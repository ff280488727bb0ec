"""The fault harness's fast scenarios (lockstep CAN faults, the stall, the delayed TPDO on
the wall clock): each must check out, with nothing sent outside the stroke."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.config import Config
from hil.errors import EXIT_OK
from hil.geometry import Platform
from lab.faults.base import Row, max_outside_m
from lab.faults.harness import SCENARIOS, run_scenario
from tests.lab.records import records_of

FAST = ["drive-silent", "tpdo-dropped", "tpdo-delayed", "emcy", "following-error", "drive-reboot",
        "stall-200ms", "bus-error-recv"]
RIDDEN_THROUGH = ("tpdo-dropped", "tpdo-delayed")  # a lost or late TPDO is no stop (issue 15)


@pytest.mark.parametrize("name", FAST)
def test_scenario_checks_out(name: str, config: Config, platform: Platform, tmp_path: Path) -> None:
    r = run_scenario(name, config, platform, tmp_path)
    assert r.skipped is None
    assert r.ok, (r.observed, {k: v for k, v in r.checks.items() if not v}, r.detail)
    assert r.limit_violations == 0 and r.max_outside_m == 0.0
    if name in RIDDEN_THROUGH:
        assert r.time_to_safe_s is None  # nothing to stop: the run went on
    else:
        assert r.time_to_safe_s is not None and 0.0 <= r.time_to_safe_s < 5.0
    assert (tmp_path / name / "telemetry.csv").exists()


def test_can_faults_name_node_and_code(config: Config, platform: Platform, tmp_path: Path) -> None:
    r = run_scenario("following-error", config, platform, tmp_path)
    assert "node 5 0x8611" in r.observed
    # A stalled leg takes the drive's following-error time-out to show: not the same tick.
    assert r.time_to_safe_s is not None and r.time_to_safe_s > 0.0


def test_bus_error_on_the_adapter(config: Config, platform: Platform, tmp_path: Path) -> None:
    r = run_scenario("bus-error", config, platform, tmp_path)
    # Whatever the master does, the drives must stop by themselves.
    assert r.checks["drives reach a safe state on their own"], r.detail
    assert r.ok, r.observed


def test_excursion_is_measured_from_what_was_sent() -> None:
    inside = [Row(0.0, "run", (0.0, 0.05, 0.1, 0.2, 0.0, -1e-12))]
    assert max_outside_m(inside, 0.2) == 0.0
    below = [*inside, Row(0.02, "run", (0.0, -0.001, 0.1, 0.1, 0.1, 0.1))]
    assert max_outside_m(below, 0.2) == pytest.approx(0.001, abs=2e-9)
    above = [Row(0.0, "run", (0.0, 0.0, 0.0, 0.0, 0.0, 0.203))]
    assert max_outside_m(above, 0.2) == pytest.approx(0.003, abs=2e-9)


def test_command_writes_the_table(tmp_path: Path) -> None:
    out = tmp_path / "faults"
    assert main(["faults", "--only", "emcy,drive-silent", "--out", str(out)]) == EXIT_OK
    data = json.loads((out / "faults.json").read_text())
    assert data["ok"] is True and [s["name"] for s in data["scenarios"]] == ["emcy", "drive-silent"]
    md = (out / "faults.md").read_text()
    assert md.startswith("| fault | expected reaction |") and "**emcy**" in md
    assert main(["faults", "--only", "nonsense", "--out", str(out)]) == 2


def test_every_scenario_is_registered() -> None:
    assert set(FAST) <= set(SCENARIOS)
    assert {"sigint", "sigterm", "second-signal", "cpu-hog", "feed-stop", "feed-flood",
            "feed-garbage", "master-killed", "bus-error", "bus-error-recv"} <= set(SCENARIOS)


def test_only_a_host_held_stop_before_the_injection_reruns_a_wall_scenario(
        config: Config, platform: Platform, tmp_path: Path) -> None:
    from lab.faults.lockstep import Lockstep, held_before_injection

    tpdo = "node 1: fault 0x8250 (TPDO1 for SYNC 63 not within 19.0 ms (node(s) 1, 2, 3, 4, 5, 6 silent))"

    def ls(faults: list[str], late_ms: float, injected: float | None, *, sent_ms: float = 0.0,
           drives_ms: float = 0.0) -> Lockstep:
        run = Lockstep(config, platform, tmp_path)
        run.summary = {"faults": faults, "fault_records": records_of(faults),
                       "late_max_ms": late_ms, "sent_late_max_ms": sent_ms,
                       "backend_summary": {"drive_tick_late_max_ms": drives_ms}}
        run.t_inject = injected
        return run

    assert held_before_injection(ls([tpdo], 28.5, None)) == 28.5  # the master itself was held
    assert held_before_injection(ls([tpdo], 3.0, None, sent_ms=21.0)) == 21.0  # inside its tick
    # the drives' own thread held (its vCPU taken) while the master ran on
    assert held_before_injection(ls([tpdo], 3.0, None, drives_ms=17.5)) == 17.5
    # the drives were slow with no thread held: a failure
    assert held_before_injection(ls([tpdo], 3.0, None, sent_ms=4.0, drives_ms=6.0)) is None
    assert held_before_injection(ls([tpdo], 28.5, 3.0)) is None  # after the injection: the scenario's
    assert held_before_injection(ls(["node 3: fault 0x8611 (following error)"], 28.5, None)) is None
    assert held_before_injection(ls([], 28.5, None)) is None
