"""The run loop's model forces of a live source (``hil.runloop``, computed in batches):
whatever the batching and however late the ticks, the peaks are those of every
command sent, computed at once. ``follow``'s LiveMotion on a scripted feed, on the
stepped clock: no sockets, the same ticks every run."""

from __future__ import annotations

import numpy as np
import pytest

from hil.backends import create_backend
from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_OK
from hil.geometry import Platform
from hil.mavlink.cue import MotionCue
from hil.mavlink.live import LiveMotion
from hil.runloop import Runner, dynamics_chunk
from hil.statics import MassModel, inverse_dynamics
from tests.mavlink.test_follow import ScriptedFeed

RATE_HZ = 50.0


class LateClock(SteppedClock):
    """A stepped clock on which every tick's work reads ``late_s`` past its deadline."""

    def __init__(self, late_s: float) -> None:
        super().__init__()
        self.late_s = late_s

    def now(self) -> float:
        return super().now() + self.late_s


class Recorded(LiveMotion):
    """LiveMotion noting every state it hands the run loop."""

    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]]

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pose, vel, acc = super().sample(t_s)
        self.rows.append((np.array(pose), np.array(vel), np.array(acc)))
        return pose, vel, acc


def test_batches_shrink_with_the_period() -> None:
    assert [dynamics_chunk(hz) for hz in (25.0, 50.0, 100.0, 200.0, 1000.0)] == [128, 128, 64, 32, 16]


@pytest.mark.parametrize("late_periods", [0.0, 0.6])
def test_live_model_forces_cover_every_command(config: Config, platform: Platform,
                                               late_periods: float) -> None:
    clock = LateClock(late_periods / RATE_HZ)
    feed = ScriptedFeed(clock)
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)
    made: list[Recorded] = []

    def factory(start: np.ndarray) -> Recorded:
        m = Recorded(feed, cue, config, platform, start, rate_hz=RATE_HZ, duration_s=12.0)
        m.rows = []
        made.append(m)
        return m

    runner = Runner(config, platform, create_backend("mirror", config, platform), clock,
                    factory, rate_hz=RATE_HZ, clock_name="sim")
    batches: list[tuple[int, np.ndarray]] = []  # (commands sent by then, the batch's poses)
    add = runner._add_dynamics

    def spy(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        batches.append((len(made[0].rows) if made else 0, q.copy()))
        add(q, qd, qdd)

    runner._add_dynamics = spy  # type: ignore[method-assign]
    result = runner.run()
    assert result.exit_code == EXIT_OK, result.summary["faults"]
    rows = made[0].rows
    chunk = dynamics_chunk(RATE_HZ)
    # Long enough for several batches (and, when late, for four to wait at once).
    assert len(rows) > 5 * chunk
    q, qd, qdd = (np.array([r[i] for r in rows]) for i in range(3))
    # Every command in exactly one batch, in order; a chunk at most, but for the last.
    assert np.array_equal(np.concatenate([b for _, b in batches]), q)
    assert all(len(b) == chunk for _, b in batches[:-1])
    # On time, a batch as soon as a chunk waits; late, not before four do.
    first = batches[0][0]
    assert first == (chunk if late_periods < 0.5 else 4 * chunk)
    res = inverse_dynamics(platform, MassModel.from_config(config), q, qd, qdd)
    assert result.summary["peak_leg_force_model_n"] == pytest.approx(
        float(res.peak_force_n.max()), rel=1e-12)
    assert result.summary["peak_leg_power_model_w"] == pytest.approx(
        float(res.peak_power_w.max()), rel=1e-12)
