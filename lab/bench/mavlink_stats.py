"""The ``mavlink`` bench's arithmetic: from what the recorders saw to the figures.

Pure: no socket, no clock. A session is the vehicle's log (send start and end
of every sample, its segment, the schedule's start time) plus, for each tick
that polled and wrote, the poll's start and end, the tag it returned (-1:
nothing new), how many samples the feed had received by then (read off the
socket: decoded, or left undecoded as superseded) and, optionally, how many of
them it decoded, the write time, and the tick's deadline, wake-up and end of
work. Times are seconds on one monotonic clock.

A tick has a **backlog** when samples were sent since the previous poll and
the sample it used is older than the newest one whose send had completed
when its poll began: older data was still queued (the poll's read limit),
or the newest was lost to a full socket. It is **stale** when the sample it
used is older than one send period (or the vehicle's actual gap, when the
vehicle itself was late: not the bridge's doing) + the tick's processing +
``AGE_SLACK_S``. An **overrun**: the tick's work ended after the next deadline.
A tick's **compute** is its wake-up to the end of its work; the **follower's
share** is the time spent in ``Follower.update`` calls that began within it
(a session's ``follower``: the start and length of each call), and the
**rest** is compute less that share.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lab.bench.mavlink_vehicle import Segment

# The vehicle's own wake-up jitter, allowed on top of one send period.
AGE_SLACK_S = 0.001


def stats(values: list[float] | np.ndarray, scale: float) -> dict[str, float | int]:
    a = np.asarray(values, dtype=np.float64) * scale
    if a.size == 0:
        return {"n": 0}
    return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "mean": round(float(a.mean()), 3), "max": round(float(a.max()), 3), "n": int(a.size)}


def follower_per_tick(clock: np.ndarray, calls: list[tuple[float, float]] | None) -> np.ndarray:
    """Seconds in the follower per clock row (due, wake, work end): the calls that began
    between its wake-up and the next one."""
    out = np.zeros(clock.shape[0])
    if not calls or clock.shape[0] == 0:
        return out
    c = np.asarray(calls, dtype=np.float64).reshape(-1, 2)
    k = np.searchsorted(clock[:, 1], c[:, 0], side="right") - 1
    ok = k >= 0
    np.add.at(out, k[ok], c[ok, 1])
    return out


def tick_table(sess: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per tick that polled and wrote: poll start/end, used tag, write time, tick timing."""
    polls = sess["polls"]
    clock = np.asarray(sess["clock"], dtype=np.float64).reshape(-1, 3)
    rows = [(*polls[p][:3], t_write) for p, t_write in sess["ticks"]]
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    # The tick a poll belongs to: the last wake-up before it.
    k = np.searchsorted(clock[:, 1], a[:, 0], side="right") - 1
    follower = follower_per_tick(clock, sess.get("follower"))
    return {"poll_start": a[:, 0], "poll_end": a[:, 1], "tag": a[:, 2].astype(np.int64),
            "write": a[:, 3], "due": clock[k, 0], "wake": clock[k, 1], "work_end": clock[k, 2],
            "follower": follower[k],
            "received": np.asarray([polls[p][3] for p, _ in sess["ticks"]], dtype=np.int64),
            "decoded": np.asarray([polls[p][4] if len(polls[p]) > 4 else polls[p][3]
                                   for p, _ in sess["ticks"]], dtype=np.int64)}


def _p99_us(values: np.ndarray) -> float | None:
    v = values[np.isfinite(values)]
    return round(float(np.percentile(v, 99)) * 1e6, 1) if v.size else None


def tick_timing(sess: dict[str, Any], lo_s: float = -np.inf, hi_s: float = np.inf) -> dict[str, Any]:
    """Every tick of a session woken in [lo_s, hi_s]: how late, how long, how often over."""
    clock = np.asarray(sess["clock"], dtype=np.float64).reshape(-1, 3)
    follower = follower_per_tick(clock, sess.get("follower"))
    period = 1.0 / float(sess["tick_hz"])
    sel = (clock[:, 1] >= lo_s) & (clock[:, 1] <= hi_s) & np.isfinite(clock[:, 2])
    due, wake, end = clock[sel, 0], clock[sel, 1], clock[sel, 2]
    compute, fol = end - wake, follower[sel]
    return {
        "ticks": int(sel.sum()),
        "overruns": int(np.sum(end > due + period)),
        "late_ms": {k: v for k, v in stats(wake - due, 1e3).items() if k != "mean"},
        "tick_compute_us": {k: v for k, v in stats(compute, 1e6).items() if k != "mean"},
        "follower_us": {k: v for k, v in stats(fol, 1e6).items() if k != "mean"},
        "rest_us": {k: v for k, v in stats(compute - fol, 1e6).items() if k != "mean"},
    }


def end_to_end(sess: dict[str, Any], segment_index: int) -> dict[str, Any]:
    """Send → setpoint ready, for each sample of a random-phase segment, at its first use."""
    log, t = sess["log"], tick_table(sess)
    start = np.asarray(log["start"])
    owner = np.asarray(log["owner"])
    mine = set(np.flatnonzero(owner == segment_index).tolist())
    lat, wait = [], []
    seen: set[int] = set()
    for tag, t_write, t_poll in zip(t["tag"].tolist(), t["write"].tolist(),
                                    t["poll_start"].tolist(), strict=True):
        if tag in mine and tag not in seen:
            seen.add(tag)
            lat.append(t_write - start[tag])
            wait.append(t_poll - start[tag])
    return {**stats(lat, 1e3), "superseded": len(mine) - len(seen),
            "sent": len(mine), "wait_for_tick_mean_ms": stats(wait, 1e3).get("mean")}


def _lost_by(t: dict[str, np.ndarray], p: int) -> int:
    """Samples lost (sent, never received) up to the tag poll ``p`` returned.

    The socket keeps the order and the feed keeps the newest, so when a poll
    returned tag u, every tag up to u had been read or lost by then.
    """
    return 0 if p < 0 else int(t["tag"][p] + 1 - t["received"][p])


def _received(t: dict[str, np.ndarray], lo: int, hi: int) -> int | None:
    """Samples ``lo..hi`` the feed received; None if no poll got as far as ``hi``."""
    used = t["tag"]
    after = np.flatnonzero(used >= hi)
    if after.size == 0:
        return None
    before = np.flatnonzero((used >= 0) & (used < lo))
    p0 = int(before[-1]) if before.size else -1
    return (hi - lo + 1) - (_lost_by(t, int(after[0])) - _lost_by(t, p0))


def input_rate(sess: dict[str, Any], segments: list[Segment], k: int,
               tick_hz: float) -> dict[str, Any]:
    """Backlog, sample age and tick timing while segment ``k`` was sent."""
    log, t = sess["log"], tick_table(sess)
    seg = segments[k]
    start, done = np.asarray(log["start"]), np.asarray(log["done"])
    owner = np.asarray(log["owner"])
    idx = np.flatnonzero(owner == k)
    t_lo = log["t0"] + log["segment_starts"][k] + 1.0 / tick_hz  # past the change of rate
    t_hi = log["t0"] + log["segment_starts"][k + 1]
    period = 1.0 / tick_hz
    sel = (t["poll_start"] >= t_lo) & (t["poll_start"] <= t_hi)
    # The newest sample whose send had completed when each poll began.
    newest = np.searchsorted(done, t["poll_start"], side="left") - 1
    prev = np.concatenate(([-1], newest[:-1]))
    backlog = (newest > prev) & (t["tag"] < newest)
    used = t["tag"] >= 0
    age = np.where(used, t["write"] - start[np.maximum(t["tag"], 0)], np.nan)
    # One send period, or the vehicle's actual gap after the used sample when it was
    # late (a stalled vehicle is not a backlog in the bridge), + this tick's processing.
    nxt = np.minimum(np.maximum(t["tag"], 0) + 1, done.size - 1)
    gap = np.maximum(1.0 / seg.rate_per_s, done[nxt] - start[np.maximum(t["tag"], 0)])
    bound = gap + (t["write"] - t["poll_start"]) + AGE_SLACK_S
    stale = used & (age > bound)
    overrun = t["work_end"] > t["due"] + period
    whole = (t["work_end"] - t["wake"])[sel]
    fol = t["follower"][sel]
    compute = whole[np.isfinite(whole)]
    first, last = float(start[idx[0]]), float(done[idx[-1]])
    n_bl, n_stale, n_over = int(backlog[sel].sum()), int(stale[sel].sum()), int(overrun[sel].sum())
    # The bridge polled to the end of the segment (it did not stop on a stall).
    through = bool(sel.any()) and float(t["poll_start"][sel][-1]) >= t_hi - 2 * period
    return {
        "rate_per_s": seg.rate_per_s,
        "sent": int(idx.size),
        "sent_rate_per_s": round((idx.size - 1) / max(last - first, 1e-9), 1),
        "sender_late_max_ms": round(1e3 * float(np.max(
            start[idx] - (log["t0"] + np.asarray(log["offsets"])[idx]))), 3),
        "received": _received(t, int(idx[0]), int(idx[-1])),
        # Of the polls in the segment: what their decodes added (the rest were superseded).
        "decoded": int(t["decoded"][sel][-1] - t["decoded"][sel][0]) if sel.sum() > 1 else 0,
        "ticks": int(sel.sum()),
        "age_ms": {kk: v for kk, v in stats(age[sel & used], 1e3).items() if kk != "mean"},
        "tick_compute_p99_us": round(float(np.percentile(compute, 99)) * 1e6, 1)
        if compute.size else None,
        "follower_p99_us": _p99_us(np.where(np.isfinite(whole), fol, np.nan)),
        "tick_less_follower_p99_us": _p99_us(whole - fol),
        "overruns": n_over,
        "backlog_ticks": n_bl,
        "stale_ticks": n_stale,
        "ran_through": through,
        "no_backlog": n_bl == 0 and n_stale == 0 and n_over == 0 and through,
    }


def verdict(row: dict[str, Any]) -> str:
    if row["no_backlog"]:
        return "clean"
    bad = [f"{row[k]} {k.removesuffix('_ticks').replace('_', ' ')}"
           for k in ("backlog_ticks", "stale_ticks", "overruns") if row[k]]
    if not row["ran_through"]:
        bad.append("bridge stopped")
    return ", ".join(bad)
