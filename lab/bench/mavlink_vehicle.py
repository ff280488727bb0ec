"""The vehicle side of the ``mavlink`` bench: tagged samples, packed ahead, sent on a schedule.

Every sample is one datagram holding HIGHRES_IMU then ATTITUDE, both encoded by
:class:`~hil.mavlink.sender.MotionSender`. Its tag (the sample's index) rides in
two places: ``time_boot_ms`` (so the feed's own monotonic check sees a clean
series) and the yaw angle, because the feed's :class:`VehicleSample` carries
the attitude but not the vehicle's timestamp. The washout does not use yaw
(rates and specific force drive it), so the tag costs the cue nothing.

Samples are packed before the timed window starts, so the send time of a
sample is one ``send`` syscall, not pymavlink's encoder: the bench measures the
bridge, not the vehicle. :func:`main` is the second process
(``python -m lab.bench.mavlink_vehicle``): it reads the schedule, reports
``ready``, waits for ``go`` and a start time, sends, and prints the send
times of every sample.
"""

from __future__ import annotations

import json
import math
import random
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

from hil.errors import InputError
from hil.mavlink.coords import Vec3, gravity_specific_force
from hil.mavlink.sender import MotionSender

# Yaw carries the tag: float32 near ±3 rad resolves 2.4e-7 rad, far below a step.
YAW0_RAD = -3.0
YAW_STEP_RAD = 2e-5
MAX_TAGS = int(6.0 / YAW_STEP_RAD)
# Random phase: each gap is this many nominal periods, uniformly.
RANDOM_GAP_PERIODS = (1.0, 1.5)


@dataclass(frozen=True)
class Segment:
    """A stretch of the schedule: ``rate_per_s`` samples per second for ``duration_s``.

    With ``random_phase`` the gaps are random (1 to 1.5 nominal periods), so
    samples land at every phase of the bridge's tick.
    """

    label: str
    rate_per_s: float
    duration_s: float
    random_phase: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_per_s) and 0 < self.rate_per_s <= 1e6):
            raise InputError(f"bench segment {self.label!r}: rate {self.rate_per_s!r}/s; "
                             "allowed: 0 < rate ≤ 1e6 samples/s")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 600):
            raise InputError(f"bench segment {self.label!r}: duration {self.duration_s!r} s; "
                             "allowed: 0 < duration ≤ 600 s")


def tag_yaw(tag: int) -> float:
    if not 0 <= tag < MAX_TAGS:
        raise InputError(f"bench tag {tag}: allowed 0..{MAX_TAGS - 1}")
    return YAW0_RAD + tag * YAW_STEP_RAD


def yaw_tag(yaw_rad: float) -> int:
    return round((yaw_rad - YAW0_RAD) / YAW_STEP_RAD)


def motion(t_s: float, tag: int) -> tuple[Vec3, Vec3, Vec3]:
    """Attitude, body rates and specific force of a gently rolling, surging vehicle."""
    w1, w2 = 2 * math.pi * 0.25, 2 * math.pi * 0.17
    att = (0.2 * math.sin(w1 * t_s), 0.035 + 0.05 * math.sin(w2 * t_s), tag_yaw(tag))
    rates = (0.2 * w1 * math.cos(w1 * t_s), 0.05 * w2 * math.cos(w2 * t_s), 0.02)
    g = gravity_specific_force(att)
    f = (g[0] + 0.8 * math.sin(2 * math.pi * 0.1 * t_s), g[1],
         g[2] + 0.3 * math.sin(2 * math.pi * 0.7 * t_s))
    return att, rates, f


def pack_sample(sender: MotionSender, tag: int, t_s: float) -> bytes:
    """One sample as one datagram: HIGHRES_IMU first, so the ATTITUDE completes it."""
    att, rates, f = motion(t_s, tag)
    boot_s = (tag + 0.5) / 1000.0  # time_boot_ms == tag (the half keeps int() exact)
    return (sender.pack(sender.highres_imu(boot_s, f, rates))
            + sender.pack(sender.attitude(boot_s, att, rates)))


def schedule(segments: Sequence[Segment], seed: int) -> tuple[list[float], list[int], list[float]]:
    """Nominal send offsets (s from the start), each sample's segment, each segment's start."""
    rng = random.Random(seed)
    offsets: list[float] = []
    owner: list[int] = []
    starts: list[float] = []
    t0 = 0.0
    for k, seg in enumerate(segments):
        starts.append(t0)
        period = 1.0 / seg.rate_per_s
        n = 0
        t = 0.0
        while t < seg.duration_s:
            offsets.append(t0 + t)
            owner.append(k)
            n += 1
            t = (t + period * rng.uniform(*RANDOM_GAP_PERIODS)) if seg.random_phase \
                else n * period
        t0 += seg.duration_s
    starts.append(t0)
    if len(offsets) > MAX_TAGS:
        raise InputError(f"bench schedule: {len(offsets)} samples; allowed at most {MAX_TAGS}")
    return offsets, owner, starts


def wait_until(t_s: float) -> None:
    # Sleep only, never spin: a spinning vehicle would take a core from the bridge on a
    # two-core host. Above a few kHz a sleep outlasts a period, so samples then go out in
    # short bursts that keep the mean rate (their send times are recorded as they are).
    left = t_s - time.perf_counter()
    if left > 0:
        time.sleep(left)


def send_paced(sock: socket.socket, sender: MotionSender, data: Sequence[bytes],
               offsets: Sequence[float], t0: float) -> tuple[list[float], list[float]]:
    """Send ``data[i]`` at ``t0 + offsets[i]``; the time before and after each send.

    Behind schedule it sends at once (no skipping): the rate achieved is reported.
    A 1 Hz HEARTBEAT goes out as a vehicle's would, outside the timed send.
    """
    start: list[float] = []
    done: list[float] = []
    next_heartbeat = t0 + 1.0
    for d, off in zip(data, offsets, strict=True):
        wait_until(t0 + off)
        if time.perf_counter() >= next_heartbeat:
            sender.heartbeat()
            next_heartbeat += 1.0
        t = time.perf_counter()
        sock.send(d)
        start.append(t)
        done.append(time.perf_counter())
    return start, done


def main() -> int:
    """The vehicle process: a JSON schedule on stdin, ``ready``, ``go T0``, sends, a JSON log.

    Its own process (``python -m lab.bench.mavlink_vehicle``), so its sending
    takes nothing from the bridge's interpreter.
    """
    try:
        job = json.loads(sys.stdin.readline())
        segments = [Segment(str(a), float(b), float(c), bool(d)) for a, b, c, d in job["segments"]]
        port = int(job["port"])
        with MotionSender(f"udpout:127.0.0.1:{port}") as sender, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sender.heartbeat()  # the bridge locks on us while we pack
            offsets, owner, starts = schedule(segments, int(job["seed"]))
            data = [pack_sample(sender, i, off) for i, off in enumerate(offsets)]
            sock.connect(("127.0.0.1", port))
            print(f"ready {len(data)}", flush=True)
            word, t0_text = sys.stdin.readline().split()
            if word != "go":
                raise InputError(f"bench vehicle: expected 'go T0', got {word!r}")
            t0 = float(t0_text)
            start, done = send_paced(sock, sender, data, offsets, t0)
        log = {"t0": t0, "offsets": offsets, "owner": owner, "segment_starts": starts,
               "start": start, "done": done}
        print("log " + json.dumps(log), flush=True)
    except Exception as exc:  # reported to the bridge side, which raises it
        print(f"error {type(exc).__name__}: {exc}", flush=True)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
