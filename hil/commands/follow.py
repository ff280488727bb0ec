"""``stewart-hil follow``: the platform follows a vehicle's motion published over MAVLink."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from hil import realtime
from hil.backends import create_backend
from hil.clock import make_clock
from hil.commands.inputs import config_and_platform, output_dir
from hil.commands.runcli import (
    Progress,
    add_backend_arguments,
    backend_options,
    format_summary,
    raise_if_refused,
    tick_rate,
)
from hil.errors import InputError
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.feed import MavlinkFeed, parse_connection, parse_source
from hil.mavlink.live import LiveMotion
from hil.mavlink.mavconfig import CUEING_MODES, MavlinkConfig, resolve
from hil.mavlink.replay import ReplayFeed, is_tlog_path
from hil.mavlink.signing import load_signing_key
from hil.mavlink.tlog import open_writer
from hil.runloop import Runner
from hil.stopflag import StopFlag, stop_on_signals


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("connection", nargs="?", default=None, metavar="CONNECTION",
                   help="pymavlink connection, e.g. udpin:127.0.0.1:14550 (default: "
                        "[mavlink] connection; listens on loopback only), or a FILE.tlog "
                        "to replay at its own pace (--clock sim allowed)")
    p.add_argument("--record", metavar="FILE.tlog",
                   help="save every packet received, with its time, as a tlog")
    p.add_argument("--source", metavar="SYSID[:COMPID]",
                   help="follow this system (default: the first heartbeating vehicle)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits); "
                        "every unsigned or wrongly signed packet is dropped")
    p.add_argument("--dof", type=int, choices=[3, 6], default=6,
                   help="3: rotations and tilt coordination only, translation held at neutral")
    p.add_argument("--cueing", choices=list(CUEING_MODES), default=None,
                   help="washout: classical washout; attitude: the vehicle's roll, pitch and yaw "
                        "(from the start) one to one, translation at neutral, for an autopilot "
                        "on the platform (default: the profile's mode)")
    p.add_argument("--profile", metavar="NAME",
                   help="cueing preset: gentle, default, aggressive, attitude or one of "
                        "[cueing.presets] (default: [cueing] profile); attitude implies "
                        "--cueing attitude")
    p.add_argument("--duration", type=float, metavar="S",
                   help="follow for S seconds, then park at home (default: until Ctrl-C)")
    p.add_argument("--loss-timeout", type=float, metavar="S",
                   help="feed lost after S s without a valid sample (default: "
                        "[mavlink] loss_timeout_s)")
    p.add_argument("--no-stream-request", action="store_true",
                   help="ask the vehicle for nothing (no SET_MESSAGE_INTERVAL or "
                        "REQUEST_DATA_STREAM) and heartbeat as an onboard controller, "
                        "not a ground station (default: [mavlink] stream_request)")
    add_backend_arguments(p)


def _cueing_line(cue: dict[str, Any]) -> str:
    line = f"  {'cueing':<20} {cue['mode']}, profile {cue['profile']}"
    if "attitude_clipped_ticks" in cue:
        line += (f"; {cue['attitude_clipped_ticks']:d} ticks clipped, "
                 f"at most {cue['attitude_max_clip_deg']:.2f}°")
    if cue["ground_settings"] or cue["time_on_ground_s"] > 0:
        line += (f"; {cue['time_on_ground_s']:.1f} s on the ground, {cue['time_in_air_s']:.1f} s "
                 f"in the air, {cue['ground_air_switches']:d} switches")
    return line


def _drops_line(feed: dict[str, Any]) -> str:
    nonzero = {k: v for k, v in feed["drops"].items() if v}
    listed = ", ".join(f"{k} {v}" for k, v in sorted(nonzero.items())) or "none"
    return f"  {'dropped':<20} {feed['drops_total']:d} ({listed})"


class _NamedFeed:
    """The feed as LiveMotion polls it, printing each silence note the feed makes
    (one line each, on stderr) as it comes: the feed returns them, the CLI prints."""

    def __init__(self, feed: MavlinkFeed) -> None:
        self.feed = feed
        self._printed = 0

    @property
    def ok(self) -> bool:
        return self.feed.ok

    def poll(self) -> VehicleSample | None:
        sample = self.feed.poll()
        notes = self.feed.notes
        if len(notes) > self._printed:
            for note in notes[self._printed:]:
                print(note, file=sys.stderr, flush=True)
            self._printed = len(notes)
        return sample


def _open_feed(connection: str, replay: bool, config: MavlinkConfig, *,
               source: tuple[int, int | None] | None, key: bytes | None,
               clock: Callable[[], float], record: str | None) -> MavlinkFeed:
    if replay:
        return ReplayFeed(connection, config, source=source, signing_key=key, clock=clock)
    # Opened first: a path that cannot be written is refused before a socket or a backend.
    recorder = open_writer(record) if record else None
    try:
        return MavlinkFeed(connection, config, source=source, signing_key=key, clock=clock,
                           record=recorder)
    except BaseException:
        if recorder is not None:
            recorder.close()
        raise


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    connection = args.connection or config.mavlink.connection
    replay = is_tlog_path(connection)
    if replay and args.record:
        raise InputError(f"--record with a replay of {connection!r}: the log is the record")
    # A log carries its own time: on a stepped clock its replay is repeatable (and fast).
    if args.clock != "wall" and not replay:
        # A stepped clock runs ahead of the wall: every packet would look late and
        # the feed lost, and no run could be repeated, since the sender is real time.
        raise InputError("--clock sim is not supported by follow: the MAVLink feed "
                         "arrives in real time; use --clock wall")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration!r}: must be a finite number of seconds > 0")
    if args.loss_timeout is not None:
        config = config.replace("mavlink", loss_timeout_s=args.loss_timeout)
    if getattr(args, "no_stream_request", False):
        config = config.replace("mavlink", stream_request=False)
    if not replay:
        parse_connection(connection)
    try:
        profile = resolve(config.cueing, args.profile, args.cueing)
    except InputError as exc:
        raise InputError(f"--profile {args.profile}: {exc}") from None
    source = parse_source(args.source) if args.source else None
    key = load_signing_key(args.signing_key) if args.signing_key else None
    rate = tick_rate(args, config)
    budget = config.mavlink.poll_budget_s
    if budget >= 0.5 / rate:
        # The poll would take half the tick or more under a flood: no room left for the rest.
        raise InputError(f"mavlink.poll_budget_s = {budget:g} s at --rate {rate:g}: must be "
                         f"below half the tick period, {0.5 / rate:g} s")
    out_dir = output_dir(args.out) if args.out else None
    clock = make_clock(args.clock)
    rt = realtime.enter(args.rt_priority)  # before the feed and the backend start threads

    motions: list[LiveMotion] = []
    # Opened before the backend, so a port in use is refused before anything is powered.
    with _open_feed(connection, replay, config.mavlink, source=source, key=key,
                    clock=clock.now, record=args.record) as feed:
        cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose, dof=args.dof,
                        profile=profile, platform=platform)

        def factory(start: np.ndarray) -> LiveMotion:
            motion = LiveMotion(_NamedFeed(feed), cue, config, platform, start, rate_hz=rate,
                                duration_s=args.duration)
            if isinstance(feed, ReplayFeed) and args.duration is None:
                # Without --duration a replay ends after its log: followed until the
                # feed went quiet and the cue faded to neutral, then parked.
                motion.follow_for_s = feed.follow_for_s(motion.follow_start_s, motion.period_s)
            motions.append(motion)
            return motion

        options = backend_options(args, str(out_dir) if out_dir else None)
        options["rate_hz"] = rate
        backend = create_backend(args.backend, config, platform, options)
        progress = Progress("follow", getattr(args, "quiet", False))
        flag = StopFlag()

        def annotate(s: dict[str, Any]) -> None:
            s["connection"] = connection
            s["realtime"] = rt
            s["feed"] = feed.summary()
            if feed.record is not None:
                s["record"] = feed.record.summary()
            s["cue"] = cue.summary()
            motion = motions[0] if motions else None
            follower = motion.follower if motion is not None else None
            s["follower"] = None if follower is None else {
                "jumps": follower.jumps,
                "clamped": follower.clamped,
                "braked": follower.braked,
                "mode_counts": dict(follower.mode_counts),
                "ticks": follower.ticks,
            }
            s["follow"] = motion.summary() if motion is not None else None
            if s["feed"]["source"] is None:
                s["events"].append("no vehicle heartbeat seen: the platform held neutral")

        with stop_on_signals(flag):
            runner = Runner(config, platform, backend, clock, factory, rate_hz=rate,
                            out_dir=out_dir, stop=flag, progress=progress, clock_name=args.clock,
                            slim_telemetry=getattr(args, "telemetry", "full") == "slim",
                            annotate=annotate)
            result = runner.run()
        progress.done()
    s = result.summary

    raise_if_refused(s, result.exit_code)
    print(f"follow {connection} on {args.backend} ({s['cue']['dof']}-DOF):")
    print("\n".join(format_summary(s)))
    feed_s = s["feed"]
    src = ":".join(str(v) for v in feed_s["source"]) if feed_s["source"] else "none"
    print(f"  {'source':<20} {src}{' (signed)' if feed_s['signing'] else ''}")
    print(_drops_line(feed_s))
    if "streams" in feed_s:
        print(f"  {'streams':<20} {feed_s['streams']['asked']}")
    if feed_s.get("link") is not None:
        print(f"  {'link':<20} {feed_s['link']['state']}, {feed_s['link_drops']:d} drops, "
              f"{feed_s['reconnects']:d} reconnects")
    if "replay" in feed_s:
        r = feed_s["replay"]
        print(f"  {'replayed':<20} {r['played']:d} of {r['records']:d} packets, "
              f"{r['span_s']:.1f} s of log")
    if "record" in s:
        rec = s["record"]
        print(f"  {'recorded':<20} {rec['packets']:d} packets to {rec['file']}"
              + (f" ({rec['error']})" if rec["error"] else ""))
    print(f"  {'feed losses':<20} {feed_s['loss_events']:d} lost, "
          f"{feed_s['recoveries']:d} recovered")
    print(f"  {'fades':<20} {s['cue']['fade_outs']:d} out, {s['cue']['fade_ins']:d} in")
    print(_cueing_line(s["cue"]))
    if s["follower"] is not None and s["follow"] is not None:
        f = s["follow"]
        print(f"  {'follower':<20} {f['tracking_max_err_mm']:.3f} mm / "
              f"{f['tracking_max_err_deg']:.3f}° max off the cue; "
              f"{s['follower']['jumps']:d} jumps, {s['follower']['clamped']:d} clamped, "
              f"{s['follower']['mode_counts'].get('govern', 0):d} held to the legs' speed, "
              f"{s['follower']['braked']:d} braked")
    if out_dir is not None:
        print(f"wrote {out_dir / 'telemetry.csv'} and {out_dir / 'summary.json'}")
    return result.exit_code
