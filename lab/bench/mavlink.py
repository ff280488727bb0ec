"""``stewart-hil bench`` section "mavlink": feed-to-setpoint latency, the tick's cost and
the input rate the bridge keeps up with. Measures, never asserts.

The bridge side is the tick ``stewart-hil follow`` runs, with its own classes
and recorders (:mod:`lab.bench.mavlink_session`): feed → cue → follower → the run
loop's IK and workspace guard → a backend write, on real UDP over 127.0.0.1.

- processing: on a stepped clock, a sample is sent from this process right
  before each tick; the tick polls it at once: socket → decode → cue →
  follower → IK → guard → write. Then the same under a flood
  (``FLOOD_PER_S``: that many samples/s, a burst of them before each tick, the
  tick to use the newest). Each with the tick's work and that work less the
  follower's share;
- end to end: on the wall clock at 50 Hz, the vehicle (a second process, so
  it takes no GIL from the bridge) sends at random gaps of 1–1.5 periods, so
  each sample waits for the next tick as it would from a real vehicle;
- input rates: the same session then sends at rising steady rates; a tick
  has a backlog when the sample it used is older than the newest one sent
  before its poll began, and is stale when that sample is older than a send
  period + its processing (the rules: :mod:`lab.bench.mavlink_stats`). A rate
  is clean with neither, no overrun and the bridge still running at its
  end; a failing rate is tried once more (a shared host stalls). When the
  run loop stops on a stall (its ``max_stall_s``), the rates it did not
  reach go on in a new session;
- tick rates (:mod:`lab.bench.mavlink_rates`): the end-to-end latency at 50, 100
  and 200 Hz, and a minute of following at 200 Hz on ``mirror`` and on ``can``.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import numpy as np

from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform
from hil.mavlink.sender import MotionSender
from lab.bench.mavlink_rates import FOLLOW_S, TICK_RATES_HZ, follow_rates, latency_row
from lab.bench.mavlink_session import (
    BACKENDS,
    TICK_HZ,
    TaggedFeed,
    lock,
    make_backend,
    open_feed,
    runner,
    session,
    written_ticks,
)
from lab.bench.mavlink_stats import end_to_end, follower_per_tick, input_rate, stats, verdict
from lab.bench.mavlink_vehicle import Segment, pack_sample

RATES_PER_S = (50.0, 200.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0)
FLOOD_PER_S = 2000.0
_WARMUP_S = 2.5  # the cue's fade-in (2 s) is over before anything is measured


class _SendingClock(SteppedClock):
    """A stepped clock that sends the next burst of datagrams right before each tick's
    work, and notes when each tick's work began and ended."""

    def __init__(self, sock: socket.socket, bursts: list[list[bytes]]) -> None:
        super().__init__()
        self._sock = sock
        self._bursts = bursts
        self.start: list[float] = []  # the send of each burst's newest datagram
        self.ticks: list[list[float]] = []  # (nan), work start, work end: as TickClock's

    def sleep_until(self, t_s: float) -> None:
        now = time.perf_counter()
        if self.ticks:
            self.ticks[-1][2] = now
        super().sleep_until(t_s)
        if len(self.start) < len(self._bursts):
            burst = self._bursts[len(self.start)]
            for d in burst[:-1]:
                self._sock.send(d)
            t = time.perf_counter()
            self._sock.send(burst[-1])
            self.start.append(t)
        self.ticks.append([float("nan"), time.perf_counter(), float("nan")])


def processing(config: Config, platform: Platform, ticks: int = 1500, skip: int = 20,
               per_tick: int = 1) -> dict[str, Any]:
    """Send → the setpoint ready, the tick polling right after the send (stepped clock).

    ``per_tick`` datagrams go out before each tick (40: a 2000 samples/s flood at
    50 Hz); the tick must use the newest, the last one sent.
    """
    if ticks <= skip:
        raise InputError(f"bench processing: {ticks} ticks; allowed: more than {skip}")
    if per_tick < 1:
        raise InputError(f"bench processing: {per_tick} datagrams per tick; allowed: at least 1")
    feed, port = open_feed(config)
    follower: list[tuple[float, float]] = []
    try:
        with MotionSender(f"udpout:127.0.0.1:{port}") as sender, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sender.heartbeat()
            lock(feed, time.perf_counter() + 5.0)
            n = ticks * per_tick
            data = [pack_sample(sender, i, i / (TICK_HZ * per_tick)) for i in range(n)]
            bursts = [data[k * per_tick:(k + 1) * per_tick] for k in range(ticks)]
            sock.connect(("127.0.0.1", port))
            tagged = TaggedFeed(feed)
            backend = make_backend("mirror", config, platform, tagged, TICK_HZ)
            clock = _SendingClock(sock, bursts)
            run = runner(config, platform, tagged, clock, backend, TICK_HZ, follower)

            def stop_when_sent(_k: int, _t: float) -> None:
                if len(clock.start) >= ticks:
                    run.stop.reason = "bench"
                    run.stop.immediate = True

            run.on_tick = stop_when_sent
            run.run()
    finally:
        feed.close()
    work = np.asarray(clock.ticks, dtype=np.float64).reshape(-1, 3)
    fol = follower_per_tick(work, follower)
    lat, poll_us, rest_us, compute, less = [], [], [], [], []
    matched = 0
    for k, (p, t_write) in enumerate(written_ticks(tagged, backend)):
        t0, t1, tag = tagged.polls[p][:3]
        if tag != (k + 1) * per_tick - 1 or k >= len(clock.start):
            continue  # the newest had not landed by the poll: not this tick's sample
        matched += 1
        if k >= skip:
            lat.append(t_write - clock.start[k])
            poll_us.append(t1 - t0)
            rest_us.append(t_write - t1)
            # The tick's work: from the end of its burst's sends to the end of its work.
            j = int(np.searchsorted(work[:, 1], t0, side="right")) - 1
            if j >= 0 and np.isfinite(work[j, 2]):
                compute.append(work[j, 2] - work[j, 1])
                less.append(work[j, 2] - work[j, 1] - fol[j])
    return {"latency_us": stats(lat, 1e6), "matched": matched, "sent": len(clock.start),
            "feed_poll_us": stats(poll_us, 1e6), "cue_to_setpoint_us": stats(rest_us, 1e6),
            "tick_compute_us": stats(compute, 1e6), "tick_less_follower_us": stats(less, 1e6),
            "superseded": feed.superseded, "over_budget": feed.over_budget,
            "budget_polls": feed.budget_polls}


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
    e2e_row: dict[str, Any] | None = None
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
            sess = session(config, platform, segs, seed + len(sessions))
            if e2e is None:
                e2e = end_to_end(sess, 1)
                e2e_row = latency_row(sess, 1, "end-to-end")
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
            "input_rates": table, "highest_rate_no_backlog_per_s": highest, "sessions": sessions,
            "e2e_session": e2e_row}


def run_bench(config: Config, platform: Platform, *, processing_ticks: int = 1500,
              e2e_s: float = 15.0, rates: tuple[float, ...] = RATES_PER_S,
              rate_s: float = 2.0, warmup_s: float = _WARMUP_S,
              attempts: int = 2, flood_per_s: float = FLOOD_PER_S,
              tick_rates: tuple[float, ...] = TICK_RATES_HZ, follow_s: float = FOLLOW_S,
              follow_backends: tuple[str, ...] = BACKENDS) -> dict[str, Any]:
    out: dict[str, Any] = {
        "tick_hz": TICK_HZ,
        "vehicle": "second process (python -m lab.bench.mavlink_vehicle); one datagram per sample "
                   "(HIGHRES_IMU + ATTITUDE), packed ahead; 127.0.0.1 UDP",
        "poll_budget_ms": config.mavlink.poll_budget_s * 1000.0,
    }
    proc = processing(config, platform, processing_ticks)
    out["processing_us"] = proc["latency_us"]
    out["processing_matched"] = f"{proc['matched']}/{proc['sent']}"
    out["processing_feed_poll_us"] = proc["feed_poll_us"]
    out["processing_cue_to_setpoint_us"] = proc["cue_to_setpoint_us"]
    out["processing_tick_us"] = proc["tick_compute_us"]
    out["processing_tick_less_follower_us"] = proc["tick_less_follower_us"]
    per_tick = max(1, round(flood_per_s / TICK_HZ))
    flood = processing(config, platform, processing_ticks, per_tick=per_tick)
    key = f"processing_flood_{flood_per_s:g}"
    out[f"{key}_us"] = flood["latency_us"]
    out[f"{key}_matched"] = f"{flood['matched']}/{flood['sent']}"
    out[f"{key}_feed_poll_us"] = flood["feed_poll_us"]
    out[f"{key}_tick_us"] = flood["tick_compute_us"]
    out[f"{key}_tick_less_follower_us"] = flood["tick_less_follower_us"]
    out[f"{key}_undecoded"] = {k: flood[k] for k in ("superseded", "over_budget", "budget_polls")}
    ladder = rate_ladder(config, platform, rates, rate_s, e2e_s=e2e_s, warmup_s=warmup_s,
                         attempts=attempts)
    e2e50 = ladder.pop("e2e_session")
    out.update(ladder)
    out.update(follow_rates(config, platform, e2e50, tick_rates=tick_rates, e2e_s=e2e_s,
                            follow_s=follow_s, backends=follow_backends, warmup_s=warmup_s))
    return out
