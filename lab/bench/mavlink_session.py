"""The ``mavlink`` bench's recorders and its wall-clock session against the vehicle process.

The bridge side is the tick ``stewart-hil follow`` runs, with its own classes:
:class:`MavlinkFeed` → :class:`MotionCue` → :class:`LiveMotion` (the
:class:`Follower`) → the run loop's IK and workspace guard → a backend write
(``mirror``, or ``can`` with six in-process virtual drives), on real UDP over
127.0.0.1. Thin recorders watch it: the feed's poll (when, and which sample it
returned, read back from the tag in the sample; see
:mod:`lab.bench.mavlink_vehicle`), the follower's update (when and how long, so
its share of a tick is known), the backend's write (when the setpoint is ready
for the backend) and the clock (each tick's deadline, wake-up and end of work).
Times are ``time.perf_counter`` (CLOCK_MONOTONIC on Linux, shared by both
processes). The figures are :mod:`lab.bench.mavlink_stats`'s.
"""

from __future__ import annotations

import json
import select
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np

from hil.backends.base import Backend, BackendOptions, Feedback, Setpoint, State
from hil.backends.mirror import MirrorBackend
from hil.clock import WallClock
from hil.config import Config
from hil.errors import InputError, StewartError
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.live import LiveMotion
from hil.runloop import Runner
from lab.bench.mavlink_vehicle import Segment, yaw_tag

TICK_HZ = 50.0
BACKENDS = ("mirror", "can")
_TIMEOUT_S = 120.0


class TaggedFeed:
    """The real feed, with each poll's time and the tag of the sample it returned."""

    def __init__(self, feed: MavlinkFeed) -> None:
        self.feed = feed
        # start, end, tag or -1, samples received so far (decoded or superseded), decoded
        self.polls: list[tuple[float, float, int, int, int]] = []

    @property
    def ok(self) -> bool:
        return self.feed.ok

    def poll(self) -> VehicleSample | None:
        t0 = time.perf_counter()
        s = self.feed.poll()
        t1 = time.perf_counter()
        tag = -1 if s is None else yaw_tag(s.attitude_rad[2])
        decoded = self.feed.accepted.get("ATTITUDE", 0)
        # The vehicle is the only sender and one datagram is one sample: every datagram
        # the poll left undecoded is a sample received and superseded.
        self.polls.append((t0, t1, tag, decoded + self.feed.superseded, decoded))
        return s


class TimedBackend(Backend):
    """A backend; notes when each setpoint reaches it, and after which poll."""

    def __init__(self, inner: Backend, feed: TaggedFeed) -> None:
        self.inner = inner
        self.name = inner.name
        self._feed = feed
        self.writes: list[tuple[int, float]] = []

    def _connect(self) -> None:
        self.inner.connect()

    def _enable(self) -> Feedback:
        return self.inner.enable()

    def _write(self, setpoint: Setpoint) -> None:
        self.writes.append((len(self._feed.polls) - 1, time.perf_counter()))
        self.inner.write(setpoint)

    def _read(self, t_s: float) -> Feedback:
        return self.inner.read(t_s)

    def _disable(self, was: State) -> None:
        self.inner.disable()

    def _close(self) -> None:
        self.inner.close()

    def summary(self) -> dict[str, Any]:
        return self.inner.summary()

    def latency_s(self, period_s: float) -> float:
        return self.inner.latency_s(period_s)


def make_backend(name: str, config: Config, platform: Platform, feed: TaggedFeed,
                 rate_hz: float) -> TimedBackend:
    """``mirror`` or ``can`` (six in-process virtual drives on a bus of its own), at neutral:
    no ramp-in, the first tick already follows."""
    strokes = [float(v) for v in platform.stroke_of(
        np.asarray(ik_one(platform, [float(v) for v in platform.neutral_pose])))]
    inner: Backend
    if name == "mirror":
        inner = MirrorBackend(config, platform, BackendOptions({"start_stroke_m": strokes}))
    elif name == "can":
        from hil.canmaster.backend import CanBackend  # lazy: canopen, for the can backend only

        inner = CanBackend(config, platform, BackendOptions({
            "channel": f"bench-{uuid.uuid4().hex[:8]}", "clock": "wall", "rate_hz": rate_hz,
            "start_stroke_m": strokes}))
    else:
        raise InputError(f"bench backend {name!r}; allowed: {', '.join(BACKENDS)}")
    return TimedBackend(inner, feed)


class TickClock(WallClock):
    """The wall clock; records each tick's deadline, wake-up and end of work."""

    def __init__(self) -> None:
        super().__init__()
        self.ticks: list[list[float]] = []  # due, wake, work end

    def sleep_until(self, t_s: float) -> None:
        now = time.perf_counter()
        if self.ticks:
            self.ticks[-1][2] = now
        super().sleep_until(t_s)
        self.ticks.append([t_s, time.perf_counter(), float("nan")])


def open_feed(config: Config) -> tuple[MavlinkFeed, int]:
    feed = MavlinkFeed("udpin:127.0.0.1:0", config.mavlink, clock=time.perf_counter)
    addr = feed.local_address
    assert addr is not None
    return feed, addr[1]


def lock(feed: MavlinkFeed, deadline_s: float) -> None:
    while feed.source is None:
        if time.perf_counter() > deadline_s:
            raise StewartError("bench: the feed saw no vehicle heartbeat")
        feed.poll()
        time.sleep(0.002)


def runner(config: Config, platform: Platform, feed: TaggedFeed, clock: Any,
           backend: Backend, rate_hz: float,
           follower_calls: list[tuple[float, float]] | None = None) -> Runner:
    """The run loop of ``follow``; each follower update's (start, duration) goes to
    ``follower_calls``."""
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)

    def factory(start: np.ndarray) -> LiveMotion:
        motion = LiveMotion(feed, cue, config, platform, start, rate_hz=rate_hz)
        if follower_calls is not None:
            motion.follower.update = _timed(motion.follower.update,  # type: ignore[method-assign]
                                            follower_calls)
        return motion

    return Runner(config, platform, backend, clock, factory, rate_hz=rate_hz)


def _timed(update: Callable[..., Any], calls: list[tuple[float, float]]) -> Callable[..., Any]:
    def timed(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return update(*args)
        finally:
            calls.append((t0, time.perf_counter() - t0))
    return timed


def written_ticks(feed: TaggedFeed, backend: TimedBackend) -> list[tuple[int, float]]:
    """(poll index, write time) of each tick that polled and then wrote."""
    out: list[tuple[int, float]] = []
    last = -1
    for poll_index, t in backend.writes:
        if poll_index > last:
            out.append((poll_index, t))
            last = poll_index
    return out


def session(config: Config, platform: Platform, segments: list[Segment], seed: int, *,
            tick_hz: float = TICK_HZ, backend: str = "mirror") -> dict[str, Any]:
    """One bridge run at ``tick_hz`` on the wall clock against the vehicle process."""
    feed, port = open_feed(config)
    job = {"port": port, "seed": seed,
           "segments": [[s.label, s.rate_per_s, s.duration_s, s.random_phase] for s in segments]}
    proc = subprocess.Popen([sys.executable, "-m", "lab.bench.mavlink_vehicle"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    follower: list[tuple[float, float]] = []
    started = False  # the run loop's first tick came, and with it the vehicle's go
    try:
        assert proc.stdin is not None
        proc.stdin.write(json.dumps(job) + "\n")
        proc.stdin.flush()
        receive(proc, "ready", feed)
        lock(feed, time.perf_counter() + 5.0)
        tagged = TaggedFeed(feed)
        timed = make_backend(backend, config, platform, tagged, tick_hz)
        clock = TickClock()
        run = runner(config, platform, tagged, clock, timed, tick_hz, follower)
        t0 = time.perf_counter() + 0.3  # the run loop is up and ticking by then
        # (a CAN bring-up takes longer: the vehicle's schedule starts when it is done)
        end = t0 + sum(s.duration_s for s in segments) + 2.0 / tick_hz

        def on_tick(_k: int, _t: float) -> None:
            nonlocal started, end
            if not started:
                started = True
                assert proc.stdin is not None
                go = max(t0, time.perf_counter() + 0.05)
                end += go - t0
                proc.stdin.write(f"go {go!r}\n")
                proc.stdin.flush()
            if time.perf_counter() > end:
                run.stop.reason = "bench"
                run.stop.immediate = True

        run.on_tick = on_tick
        summary = run.run().summary
        if not started:  # refused before its first tick: the vehicle never got its go
            raise StewartError(f"bench: the {backend} run at {tick_hz:g} Hz never ticked: "
                               + "; ".join(summary["faults"][:2]))
        log = json.loads(receive(proc, "log", None))
    finally:
        feed.close()
        try:
            proc.wait(0.0 if not started else 5.0)
        except subprocess.TimeoutExpired:
            proc.kill()  # our own child, by its handle
            proc.wait()
    stopped = summary["stopped_by"]
    return {"log": log, "polls": tagged.polls, "ticks": written_ticks(tagged, timed),
            "clock": clock.ticks, "follower": follower, "overruns": summary["overruns"],
            "skipped": summary["skipped"], "late_p99_ms": summary["late_p99_ms"],
            "late_max_ms": summary["late_max_ms"], "tick_hz": tick_hz, "backend": backend,
            "stopped_by": None if stopped == "bench" else stopped,
            "faults": list(summary["faults"]), "feed": feed.summary()}


def receive(proc: subprocess.Popen[str], word: str, feed: MavlinkFeed | None) -> str:
    """The vehicle's next line, which must start with ``word``; the feed is polled meanwhile
    (so it locks on the vehicle's heartbeat while the vehicle packs)."""
    assert proc.stdout is not None
    deadline = time.perf_counter() + _TIMEOUT_S
    while not select.select([proc.stdout], [], [], 0.005)[0]:
        if feed is not None:
            feed.poll()
        if proc.poll() is not None or time.perf_counter() > deadline:
            raise StewartError(f"bench: the vehicle process ended (exit {proc.poll()}) "
                               f"before '{word}'")
    kind, _, body = proc.stdout.readline().strip().partition(" ")
    if kind != word:
        raise StewartError(f"bench: the vehicle process said {kind} {body[:200]}")
    return body
