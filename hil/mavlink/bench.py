"""``stewart-hil bench`` section "mavlink": feed-to-setpoint latency and the input rate
the bridge keeps up with. Measures, never asserts.

The bridge side is the tick ``stewart-hil follow`` runs, with its own classes:
:class:`MavlinkFeed` → :class:`MotionCue` → :class:`LiveMotion` (the
:class:`Follower`) → the run loop's IK and workspace guard → a ``mirror``
backend write, on real UDP over 127.0.0.1. Three thin recorders watch it: the
feed's poll (when, and which sample it returned, read back from the tag in
the sample; see :mod:`hil.mavlink.benchvehicle`), the backend's write (when
the setpoint is ready for the backend) and the clock (each tick's deadline,
wake-up and end of work). Times are ``time.perf_counter`` (CLOCK_MONOTONIC on
Linux, shared by both processes).

- processing: on a stepped clock, a sample is sent from this process right
  before each tick; the tick polls it at once: socket → decode → cue →
  follower → IK → guard → write;
- end to end: on the wall clock at 50 Hz, the vehicle (a second process, so
  it takes no GIL from the bridge) sends at random gaps of 1–1.5 periods, so
  each sample waits for the next tick as it would from a real vehicle;
- input rates: the same session then sends at rising steady rates; a tick
  has a backlog when the sample it used is older than the newest one sent
  before its poll began, and is stale when that sample is older than a send
  period + its processing (the rules: :mod:`hil.mavlink.benchstats`). A rate
  is clean with neither, no overrun and the bridge still running at its
  end; a failing rate is tried once more (a shared host stalls). When the
  run loop stops on a stall (its ``max_stall_s``), the rates it did not
  reach go on in a new session.
"""

from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np

from hil.backends.base import BackendOptions, Setpoint
from hil.backends.mirror import MirrorBackend
from hil.clock import SteppedClock, WallClock
from hil.config import Config
from hil.errors import InputError, StewartError
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.mavlink.benchstats import end_to_end, input_rate, stats, verdict
from hil.mavlink.benchvehicle import Segment, pack_sample, yaw_tag
from hil.mavlink.cue import MotionCue
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.frames import VehicleSample
from hil.mavlink.live import LiveMotion
from hil.mavlink.sender import MotionSender
from hil.runloop import Runner

TICK_HZ = 50.0
RATES_PER_S = (50.0, 200.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0)
_WARMUP_S = 2.5  # the cue's fade-in (2 s) is over before anything is measured
_TIMEOUT_S = 120.0


class _TaggedFeed:
    """The real feed, with each poll's time and the tag of the sample it returned."""

    def __init__(self, feed: MavlinkFeed) -> None:
        self.feed = feed
        self.polls: list[tuple[float, float, int, int]] = []  # start, end, tag or -1, accepted

    @property
    def ok(self) -> bool:
        return self.feed.ok

    def poll(self) -> VehicleSample | None:
        t0 = time.perf_counter()
        s = self.feed.poll()
        t1 = time.perf_counter()
        tag = -1 if s is None else yaw_tag(s.attitude_rad[2])
        self.polls.append((t0, t1, tag, self.feed.accepted.get("ATTITUDE", 0)))
        return s


class _TimedMirror(MirrorBackend):
    """The mirror backend; notes when each setpoint reaches it, and after which poll."""

    def __init__(self, config: Config, platform: Platform, feed: _TaggedFeed) -> None:
        strokes = [float(v) for v in platform.stroke_of(
            np.asarray(ik_one(platform, [float(v) for v in platform.neutral_pose])))]
        # Starting at neutral: no ramp-in, the first tick already follows.
        super().__init__(config, platform, BackendOptions({"start_stroke_m": strokes}))
        self._feed = feed
        self.writes: list[tuple[int, float]] = []

    def write(self, setpoint: Setpoint) -> None:
        self.writes.append((len(self._feed.polls) - 1, time.perf_counter()))
        super().write(setpoint)


class _TickClock(WallClock):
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


class _SendingClock(SteppedClock):
    """A stepped clock that sends the next datagram right before each tick's work."""

    def __init__(self, sock: socket.socket, data: list[bytes]) -> None:
        super().__init__()
        self._sock = sock
        self._data = data
        self.start: list[float] = []

    def sleep_until(self, t_s: float) -> None:
        super().sleep_until(t_s)
        if len(self.start) < len(self._data):
            t = time.perf_counter()
            self._sock.send(self._data[len(self.start)])
            self.start.append(t)


def _open_feed(config: Config) -> tuple[MavlinkFeed, int]:
    feed = MavlinkFeed("udpin:127.0.0.1:0", config.mavlink, clock=time.perf_counter)
    addr = feed.local_address
    assert addr is not None
    return feed, addr[1]


def _lock(feed: MavlinkFeed, deadline_s: float) -> None:
    while feed.source is None:
        if time.perf_counter() > deadline_s:
            raise StewartError("bench: the feed saw no vehicle heartbeat")
        feed.poll()
        time.sleep(0.002)


def _runner(config: Config, platform: Platform, feed: _TaggedFeed, clock: Any,
            backend: _TimedMirror, rate_hz: float) -> Runner:
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)

    def factory(start: np.ndarray) -> LiveMotion:
        return LiveMotion(feed, cue, config, platform, start, rate_hz=rate_hz)

    return Runner(config, platform, backend, clock, factory, rate_hz=rate_hz)


def _ticks(feed: _TaggedFeed, backend: _TimedMirror) -> list[tuple[int, float]]:
    """(poll index, write time) of each tick that polled and then wrote."""
    out: list[tuple[int, float]] = []
    last = -1
    for poll_index, t in backend.writes:
        if poll_index > last:
            out.append((poll_index, t))
            last = poll_index
    return out


def processing(config: Config, platform: Platform, ticks: int = 1500,
               skip: int = 20) -> dict[str, Any]:
    """Send → the setpoint ready, the tick polling right after the send (stepped clock)."""
    if ticks <= skip:
        raise InputError(f"bench processing: {ticks} ticks; allowed: more than {skip}")
    feed, port = _open_feed(config)
    try:
        with MotionSender(f"udpout:127.0.0.1:{port}") as sender, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sender.heartbeat()
            _lock(feed, time.perf_counter() + 5.0)
            data = [pack_sample(sender, i, i / TICK_HZ) for i in range(ticks)]
            sock.connect(("127.0.0.1", port))
            tagged = _TaggedFeed(feed)
            backend = _TimedMirror(config, platform, tagged)
            clock = _SendingClock(sock, data)
            runner = _runner(config, platform, tagged, clock, backend, TICK_HZ)

            def stop_when_sent(_k: int, _t: float) -> None:
                if len(clock.start) >= ticks:
                    runner.stop.reason = "bench"
                    runner.stop.immediate = True

            runner.on_tick = stop_when_sent
            runner.run()
    finally:
        feed.close()
    lat, poll_us, rest_us = [], [], []
    matched = 0
    for k, (p, t_write) in enumerate(_ticks(tagged, backend)):
        t0, t1, tag, _ = tagged.polls[p]
        if tag != k or k >= len(clock.start):
            continue  # the send had not landed by the poll: not this tick's sample
        matched += 1
        if k >= skip:
            lat.append(t_write - clock.start[k])
            poll_us.append(t1 - t0)
            rest_us.append(t_write - t1)
    return {"latency_us": stats(lat, 1e6), "matched": matched, "sent": len(clock.start),
            "feed_poll_us": stats(poll_us, 1e6), "cue_to_setpoint_us": stats(rest_us, 1e6)}


def _session(config: Config, platform: Platform, segments: list[Segment],
             seed: int) -> dict[str, Any]:
    """One bridge run at 50 Hz on the wall clock against the vehicle process."""
    feed, port = _open_feed(config)
    job = {"port": port, "seed": seed,
           "segments": [[s.label, s.rate_per_s, s.duration_s, s.random_phase] for s in segments]}
    proc = subprocess.Popen([sys.executable, "-m", "hil.mavlink.benchvehicle"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdin is not None
        proc.stdin.write(json.dumps(job) + "\n")
        proc.stdin.flush()
        _receive(proc, "ready", feed)
        _lock(feed, time.perf_counter() + 5.0)
        tagged = _TaggedFeed(feed)
        backend = _TimedMirror(config, platform, tagged)
        clock = _TickClock()
        runner = _runner(config, platform, tagged, clock, backend, TICK_HZ)
        t0 = time.perf_counter() + 0.3  # the run loop is up and ticking by then
        end = t0 + sum(s.duration_s for s in segments) + 2.0 / TICK_HZ

        def stop_at_end(_k: int, _t: float) -> None:
            if time.perf_counter() > end:
                runner.stop.reason = "bench"
                runner.stop.immediate = True

        runner.on_tick = stop_at_end
        proc.stdin.write(f"go {t0!r}\n")
        proc.stdin.flush()
        summary = runner.run().summary
        log = json.loads(_receive(proc, "log", None))
    finally:
        feed.close()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()  # our own child, by its handle
            proc.wait()
    stopped = summary["stopped_by"]
    return {"log": log, "polls": tagged.polls, "ticks": _ticks(tagged, backend),
            "clock": clock.ticks, "overruns": summary["overruns"],
            "stopped_by": None if stopped == "bench" else stopped,
            "faults": list(summary["faults"])}


def _receive(proc: subprocess.Popen[str], word: str, feed: MavlinkFeed | None) -> str:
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


def rate_ladder(config: Config, platform: Platform, rates: tuple[float, ...] = RATES_PER_S,
                seconds: float = 2.0, *, e2e_s: float = 15.0, warmup_s: float = _WARMUP_S,
                attempts: int = 2, seed: int = 20240603) -> dict[str, Any]:
    """End to end at random phase, then each rate; failing rates get another attempt.

    A bridge that stops (a stall over the run loop's limit) ends its session;
    the rates it did not reach go on in a new session of the same attempt.
    """
    if not rates or list(rates) != sorted(set(rates)):
        raise InputError(f"bench rates {rates!r}: allowed: distinct, rising, at least one")
    best: dict[float, dict[str, Any]] = {}
    e2e: dict[str, Any] | None = None
    sessions: list[dict[str, Any]] = []
    todo = list(rates)
    for attempt in range(1, attempts + 1):
        pending = list(todo)
        while pending:
            segs = [Segment("warmup", TICK_HZ, warmup_s)]
            if e2e is None:
                segs.append(Segment("end-to-end", TICK_HZ, e2e_s, random_phase=True))
            first = len(segs)
            segs += [Segment(f"{r:g}/s", r, seconds) for r in pending]
            sess = _session(config, platform, segs, seed + len(sessions))
            if e2e is None:
                e2e = end_to_end(sess, 1)
            sessions.append({"attempt": attempt, "rates": pending, "stopped_by": sess["stopped_by"],
                             "faults": sess["faults"], "overruns": sess["overruns"]})
            done = 0
            for j, r in enumerate(pending):
                res = input_rate(sess, segs, first + j, TICK_HZ)
                if res["ticks"] == 0 and done > 0 and sess["stopped_by"] is not None:
                    break  # never reached: the bridge had stopped; next session
                res["attempt"] = attempt
                if r not in best or res["no_backlog"]:
                    best[r] = res
                done += 1
                if not res["ran_through"] and sess["stopped_by"] is not None:
                    break
            pending = pending[done:]
        todo = [r for r in todo if not best[r]["no_backlog"]]
        if not todo:
            break
    table = [best[r] for r in rates]
    highest: float | None = None
    for row in table:
        if not row["no_backlog"]:
            break
        highest = row["rate_per_s"]
    return {"end_to_end_ms": e2e, "verdicts": {f"{r['rate_per_s']:g}/s": verdict(r) for r in table},
            "input_rates": table, "highest_rate_no_backlog_per_s": highest, "sessions": sessions}


def run_bench(config: Config, platform: Platform, *, processing_ticks: int = 1500,
              e2e_s: float = 15.0, rates: tuple[float, ...] = RATES_PER_S,
              rate_s: float = 2.0, warmup_s: float = _WARMUP_S,
              attempts: int = 2) -> dict[str, Any]:
    out: dict[str, Any] = {
        "tick_hz": TICK_HZ,
        "vehicle": "second process (python -m hil.mavlink.benchvehicle); one datagram per sample "
                   "(HIGHRES_IMU + ATTITUDE), packed ahead; 127.0.0.1 UDP",
    }
    proc = processing(config, platform, processing_ticks)
    out["processing_us"] = proc["latency_us"]
    out["processing_matched"] = f"{proc['matched']}/{proc['sent']}"
    out["processing_feed_poll_us"] = proc["feed_poll_us"]
    out["processing_cue_to_setpoint_us"] = proc["cue_to_setpoint_us"]
    out.update(rate_ladder(config, platform, rates, rate_s, e2e_s=e2e_s, warmup_s=warmup_s,
                           attempts=attempts))
    return out
