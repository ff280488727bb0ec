"""``stewart-hil follow``: the platform follows a vehicle's motion published over MAVLink."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from hil import realtime
from hil.backends import create_backend
from hil.clock import make_clock
from hil.commands.common import config_and_platform, output_dir
from hil.commands.runcommon import (
    Progress,
    add_backend_arguments,
    backend_options,
    format_summary,
    raise_if_refused,
    tick_rate,
)
from hil.errors import InputError
from hil.mavlink.cue import MotionCue
from hil.mavlink.feed import MavlinkFeed, parse_connection, parse_source
from hil.mavlink.live import LiveMotion
from hil.mavlink.signing import load_signing_key
from hil.runloop import Runner
from hil.stopflag import StopFlag, stop_on_signals


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("connection", nargs="?", default=None, metavar="CONNECTION",
                   help="pymavlink connection, e.g. udpin:127.0.0.1:14550 (default: "
                        "[mavlink] connection; listens on loopback only)")
    p.add_argument("--source", metavar="SYSID[:COMPID]",
                   help="follow this system (default: the first heartbeating vehicle)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits); "
                        "every unsigned or wrongly signed packet is dropped")
    p.add_argument("--dof", type=int, choices=[3, 6], default=6,
                   help="3: rotations and tilt coordination only, translation held at neutral")
    p.add_argument("--duration", type=float, metavar="S",
                   help="follow for S seconds, then park at home (default: until Ctrl-C)")
    p.add_argument("--loss-timeout", type=float, metavar="S",
                   help="feed lost after S s without a valid sample (default: "
                        "[mavlink] loss_timeout_s)")
    add_backend_arguments(p)


def _drops_line(feed: dict[str, Any]) -> str:
    nonzero = {k: v for k, v in feed["drops"].items() if v}
    listed = ", ".join(f"{k} {v}" for k, v in sorted(nonzero.items())) or "none"
    return f"  {'dropped':<20} {feed['drops_total']:d} ({listed})"


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    if args.clock != "wall":
        # A stepped clock runs ahead of the wall: every packet would look late and
        # the feed lost, and no run could be repeated, since the sender is real time.
        raise InputError("--clock sim is not supported by follow: the MAVLink feed "
                         "arrives in real time; use --clock wall")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration!r}: must be a finite number of seconds > 0")
    if args.loss_timeout is not None:
        config = config.replace("mavlink", loss_timeout_s=args.loss_timeout)
    connection = args.connection or config.mavlink.connection
    parse_connection(connection)
    source = parse_source(args.source) if args.source else None
    key = load_signing_key(args.signing_key) if args.signing_key else None
    rate = tick_rate(args, config)
    out_dir = output_dir(args.out) if args.out else None
    clock = make_clock(args.clock)
    rt = realtime.enter(args.rt_priority)  # before the feed and the backend start threads

    motions: list[LiveMotion] = []
    # Opened before the backend, so a port in use is refused before anything is powered.
    with MavlinkFeed(connection, config.mavlink, source=source, signing_key=key,
                     clock=clock.now) as feed:
        cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose, dof=args.dof)

        def factory(start: np.ndarray) -> LiveMotion:
            motion = LiveMotion(feed, cue, config, platform, start, rate_hz=rate,
                                duration_s=args.duration)
            motions.append(motion)
            return motion

        options = backend_options(args, str(out_dir) if out_dir else None)
        options["rate_hz"] = rate
        backend = create_backend(args.backend, config, platform, options)
        progress = Progress("follow", getattr(args, "quiet", False))
        flag = StopFlag()
        with stop_on_signals(flag):
            runner = Runner(config, platform, backend, clock, factory, rate_hz=rate,
                            out_dir=out_dir, stop=flag, progress=progress, clock_name=args.clock,
                            slim_telemetry=getattr(args, "telemetry", "full") == "slim")
            result = runner.run()
        progress.done()
        s = result.summary
        s["connection"] = connection
        s["realtime"] = rt
        s["feed"] = feed.summary()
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
    if out_dir is not None:
        (out_dir / "summary.json").write_text(json.dumps(s, indent=2) + "\n")

    raise_if_refused(s, result.exit_code)
    print(f"follow {connection} on {args.backend} ({args.dof}-DOF):")
    print("\n".join(format_summary(s)))
    feed_s = s["feed"]
    src = ":".join(str(v) for v in feed_s["source"]) if feed_s["source"] else "none"
    print(f"  {'source':<20} {src}{' (signed)' if feed_s['signing'] else ''}")
    print(_drops_line(feed_s))
    print(f"  {'feed losses':<20} {feed_s['loss_events']:d} lost, "
          f"{feed_s['recoveries']:d} recovered")
    print(f"  {'fades':<20} {s['cue']['fade_outs']:d} out, {s['cue']['fade_ins']:d} in")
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
