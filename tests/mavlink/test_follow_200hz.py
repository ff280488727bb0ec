"""``stewart-hil follow --rate 200`` end to end on ``mirror``: the synthetic vehicle of
test_follow at 50 Hz over real UDP, the bridge at four ticks per sample.

Safety and bounds only (every setpoint inside the workspace and the strokes, every
leg within its speed, parked at home, the feed never lost); how late ticks were is
the bench's (``stewart-hil bench --only mavlink``, ``follow_200hz``), not a test's.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_OK, EXIT_USAGE
from hil.geometry import Platform
from tests.mavlink.test_follow import Vehicle, assert_parked, assert_safe, flying, free_port

RATE_HZ = 200
DURATION_S = 3


def test_follows_at_200_hz_on_mirror(tmp_path: Path, platform: Platform) -> None:
    port = free_port()
    with flying(Vehicle(port)):
        code = main(["follow", f"udpin:127.0.0.1:{port}", "--backend", "mirror",
                     "--rate", str(RATE_HZ), "--duration", str(DURATION_S),
                     "--out", str(tmp_path), "--quiet"])
    s = json.loads((tmp_path / "summary.json").read_text())
    rows = list(csv.DictReader((tmp_path / "telemetry.csv").open()))
    assert code == EXIT_OK, s["faults"]
    assert s["rate_hz"] == RATE_HZ
    assert_safe(s, rows, platform)
    assert_parked(s, rows)
    # Every follow tick advanced the follower once, skipped deadlines caught up.
    assert s["follow"]["follow_ticks"] + s["follow"]["dropped_ticks"] == RATE_HZ * DURATION_S
    assert s["feed"]["loss_events"] == 0 and s["feed"]["accepted"]["ATTITUDE"] > 50
    # Four ticks a sample: most polls find nothing new, and the cue holds the last one.
    assert 50 < s["follow"]["samples"] < s["follow"]["follow_ticks"]
    assert s["feed"]["poll_budget_s"] == pytest.approx(0.00025)


def test_a_poll_budget_that_leaves_no_room_in_the_tick_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "budget.toml"
    cfg.write_text("[mavlink]\npoll_budget_s = 0.003\n")
    out = tmp_path / "out"
    code = main(["--config", str(cfg), "follow", f"udpin:127.0.0.1:{free_port()}",
                 "--rate", str(RATE_HZ), "--out", str(out), "--quiet"])
    assert code == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "poll_budget_s = 0.003 s at --rate 200" in err
    assert "below half the tick period, 0.0025 s" in err
    assert not out.exists()  # refused before anything ran
