"""Fuzzed MAVLink streams through the whole follow chain, wired as ``stewart-hil follow``
wires it: a real UDP socket on 127.0.0.1 → MavlinkFeed → MotionCue (washout, fades) →
LiveMotion (the streaming follower) → the run loop's IK → its workspace guard → a backend.

The run is on the stepped clock (the feed reads the same clock), so it takes no wall time
and the datagrams for tick k are sent just before tick k. Every setpoint that went to the
backend must be finite, inside the stroke, and come from a pose inside the workspace
(joint cones, conditioning); and since the follower keeps its targets inside, the guard
must never have had to refuse one.
"""

from __future__ import annotations

import csv
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.backends.base import BackendOptions, Setpoint
from hil.backends.mirror import MirrorBackend
from hil.clock import SteppedClock
from hil.config import Config, load_config
from hil.errors import EXIT_OK
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.mavlink.cue import MotionCue
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.live import LiveMotion
from hil.runloop import Runner
from hil.telemetry import LEGS, POSE
from hil.workspace import evaluate
from tests.fuzz.mavgen import Link, Motion, Packer, motions

BASE = load_config()
PLATFORM = Platform.from_config(BASE)
# Cueing that asks for far more than the workspace has, and fades in a few ticks: the
# follower's clamp and brake, not the washout's gentleness, must keep it inside.
WILD = BASE.replace(
    "cueing", translational_scale=1.0, translational_limit_m_s2=50.0,
    translational_hp_omega_rad_s=0.3, translational_hp_break_rad_s=0.05, rotational_scale=1.0,
    rotational_limit_rad_s=5.0, rotational_hp_omega_rad_s=0.1, tilt_rate_limit_deg_s=90.0,
    tilt_max_deg=45.0,
).replace("mavlink", fade_in_s=0.05, fade_out_s=0.05, loss_timeout_s=0.1)
CONFIGS = {"default": BASE, "wild": WILD}
HEARTBEAT_EVERY = 25  # ticks

parts = st.one_of(
    *[st.tuples(st.just("motion"), motions())] * 6,
    st.tuples(st.just("raw"), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("other"), motions()),
)
# Segments of a few datagrams repeated tick after tick: a held extreme (a sustained
# acceleration, a steady roll rate) is what drives a washout to the workspace's edge.
# Mostly with a clean attitude message alongside (the feed has a sample only with one).
carriers = st.one_of(st.none(), *[st.tuples(st.just("motion"), motions(
    ("ATTITUDE", "ATTITUDE_QUATERNION", "SIM_STATE"), dirty=False))] * 3)
segments = st.tuples(carriers, st.lists(parts, max_size=2), st.integers(1, 25))
streams = st.lists(segments, min_size=1, max_size=6).map(
    lambda segs: [([c] if c else []) + ps for c, ps, n in segs for _ in range(n)])


class RecordingMirror(MirrorBackend):
    """The mirror backend, keeping every setpoint it was given."""

    def __init__(self, config: Config, platform: Platform, options: BackendOptions) -> None:
        super().__init__(config, platform, options)
        self.written: list[Setpoint] = []

    def _write(self, setpoint: Setpoint) -> None:
        self.written.append(setpoint)
        super()._write(setpoint)


def datagram(part: tuple[str, Any], vehicle: Packer, other: Packer, t_s: float) -> bytes:
    kind, v = part
    if kind == "raw":
        return bytes(v)
    m: Motion = v
    return (vehicle if kind == "motion" else other).motion(m, t_s)


def fly(config: Config, dof: int, stream: list[list[tuple[str, Any]]], out: Path
        ) -> tuple[dict[str, Any], list[Setpoint], LiveMotion]:
    rate = config.scheduler.rate_hz
    clock = SteppedClock()
    neutral = PLATFORM.neutral_pose
    start = [float(v) for v in PLATFORM.stroke_of(ik_one(PLATFORM, list(neutral)))]
    backend = RecordingMirror(config, PLATFORM, BackendOptions({"start_stroke_m": start}))
    made: list[LiveMotion] = []
    # Half a second past the stream: the feed is lost, the cue fades out, then the park.
    follow_s = len(stream) / rate + 0.5
    with MavlinkFeed("udpin:127.0.0.1:0", config.mavlink, clock=clock.now) as feed:
        link = Link(feed)
        vehicle, other = Packer(1), Packer(2)
        cue = MotionCue(config.cueing, config.mavlink, neutral, dof=dof)

        def factory(start_pose: np.ndarray) -> LiveMotion:
            made.append(LiveMotion(feed, cue, config, PLATFORM, start_pose, rate_hz=rate,
                                   duration_s=follow_s))
            return made[0]

        def on_tick(k: int, _t: float) -> None:
            t_s = k / rate
            if k % HEARTBEAT_EVERY == 0:
                link.send(vehicle.heartbeat())
            for p in stream[k] if k < len(stream) else ():
                link.send(datagram(p, vehicle, other, t_s))

        try:
            result = Runner(config, PLATFORM, backend, clock, factory, rate_hz=rate, out_dir=out,
                            clock_name="sim", on_tick=on_tick).run()
        finally:
            link.close()
    return result.summary, backend.written, made[0]


@given(st.sampled_from(sorted(CONFIGS)), st.sampled_from([6, 6, 3]), streams)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fuzzed_streams_never_get_past_the_guard(name: str, dof: int,
                                                 stream: list[list[tuple[str, Any]]]) -> None:
    with tempfile.TemporaryDirectory(prefix="fuzz-follow-") as tmp:
        out = Path(tmp)
        summary, written, motion = fly(CONFIGS[name], dof, stream, out)
        rows = list(csv.DictReader((out / "telemetry.csv").open()))
    assert summary["faults"] == [], summary["faults"]
    assert summary["guard_refusals"] == 0 and summary["limit_violations"] == 0
    assert summary["exit_code"] == EXIT_OK and motion.summary()["parked"]
    assert len(written) == len(rows) == summary["ticks"] > 0
    stroke = np.array([s.stroke_m for s in written])
    assert np.isfinite(stroke).all()
    assert stroke.min() >= -1e-9 and stroke.max() <= PLATFORM.stroke_m + 1e-9
    assert all(math.isfinite(v) for s in written for v in (*s.velocity_m_s, *s.pulse_us))
    poses = np.array([[float(r[f"cmd_{p}"]) for p in POSE] for r in rows])
    assert np.isfinite(poses).all()
    assert bool(evaluate(PLATFORM, poses).ok.all())  # joint cones, conditioning, stroke
    # The pose logged is the pose whose legs were sent (telemetry keeps 9 digits).
    logged = np.array([[float(r[f"cmd_stroke{i}_m"]) for i in LEGS] for r in rows])
    assert np.array_equal(logged, stroke)
    legs = np.array([ik_one(PLATFORM, list(p)) for p in poses]) - PLATFORM.home_leg_m
    assert np.abs(legs - stroke).max() < 1e-6
    if dof == 3:  # rotations only while following; the park then descends
        following = np.array([r["phase"] == "follow" for r in rows])
        assert np.abs(poses[following, :3] - PLATFORM.neutral_pose[:3]).max() < 1e-9
