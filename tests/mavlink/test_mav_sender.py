"""The demo sender: its synthetic flight (the ``turns`` profile), and ``stewart-hil feed-sim``
end to end as the soak and the fault harness launch it (``python -m hil.cli feed-sim``)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hil.mavlink.coords import G0_M_S2
from hil.mavlink.cue import MotionCue
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.mavconfig import CueingConfig, MavlinkConfig
from hil.mavlink.sender import SyntheticFlight

KEY = bytes(range(32, 64))


def test_synthetic_turn_is_coordinated_and_plausible() -> None:
    flight = SyntheticFlight(turbulence=0.0)
    states = [flight.step(0.02) for _ in range(round(48 / 0.02))]
    banks = np.array([s.attitude_rad[0] for s in states])
    assert banks.max() > math.radians(24) and banks.min() < -math.radians(24)
    for s in states:
        f = s.specific_force_m_s2
        # Coordinated: no side force, and the load factor 1/cos(bank) (plus surge).
        assert abs(f[1]) < 0.01
        assert -f[2] <= G0_M_S2 / math.cos(math.radians(25)) + 0.05
        assert np.linalg.norm(f) < 2 * G0_M_S2


def _sender(port: int, seconds: float, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "feed-sim", f"udpout:127.0.0.1:{port}", "--profile",
         "turns", "--rate", "50", "--duration", str(seconds), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )


def test_the_sender_module_drives_a_feed_and_cue(tmp_path: Path) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    feed = MavlinkFeed("udpin:127.0.0.1:0", MavlinkConfig(), signing_key=KEY,
                       clock=time.monotonic)
    cue = MotionCue(CueingConfig(), MavlinkConfig(), (0.0, 0.0, 0.1, 0.0, 0.0, 0.0))
    addr = feed.local_address
    assert addr is not None
    proc = _sender(addr[1], 3.0, "--signing-key", str(key_file), "--fault", "unsigned",
                   "--fault", "bad_signature", "--fault", "garbage", "--fault-rate", "10")
    poses = []
    with feed:
        end = time.monotonic() + 8.0
        last = time.monotonic()
        while time.monotonic() < end and (proc.poll() is None or not feed.lost):
            now = time.monotonic()
            out = cue.step(feed.poll(), feed.ok, max(now - last, 1e-3))
            last = now
            poses.append(out.pose)
            time.sleep(0.02)
        _, err = proc.communicate(timeout=5)
        assert proc.returncode == 0, err
        s = feed.summary()
    assert s["source"] == [1, 1] and s["signing"]
    assert s["accepted"]["ATTITUDE"] > 100 and s["accepted"]["HIGHRES_IMU"] > 100
    assert s["drops"]["unsigned"] + s["drops"]["bad_signature"] + s["drops"]["garbage"] > 5
    assert s["loss_events"] == 1 and s["events"][-1]["event"] == "lost"
    assert s["force_source"] == "HIGHRES_IMU"
    p = np.array(poses)
    assert np.all(np.isfinite(p))
    # It moved, within a few centimetres and the tilt cap plus the rotational channel.
    assert np.abs(p[:, 3:]).max() > 1e-3
    assert np.abs(p[:, :3] - [0.0, 0.0, 0.1]).max() < 0.12
    assert np.abs(p[:, 3:]).max() < math.radians(40)


def test_the_sender_refuses_a_bad_key_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    bad.write_text("not a key")
    proc = _sender(9, 0.1, "--signing-key", str(bad))
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 2 and b"signing key" in err
