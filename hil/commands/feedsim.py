"""``stewart-hil feed-sim``: publish a scripted flight over MAVLink, as a vehicle would.

For demos and tests of ``stewart-hil follow`` without a flight simulator: the
profile (``hil.mavlink.flights``) is flown in real time at ``--rate`` Hz on
absolute deadlines and sent as a fixed-wing autopilot (system 1, component 1
by default): HEARTBEAT at 1 Hz, ATTITUDE (or ATTITUDE_QUATERNION) and
HIGHRES_IMU per sample, LOCAL_POSITION_NED at 10 Hz. ``--fault`` mixes in bad
packets that the bridge must drop.
"""

from __future__ import annotations

import argparse
import math

from hil.errors import InputError
from hil.mavlink.feed import parse_connection
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.mavlink.publish import POSITION_RATE_HZ, PublishReport, publish
from hil.mavlink.sender import FAULTS, MotionSender
from hil.mavlink.signing import load_signing_key
from hil.stopflag import StopFlag, stop_on_signals

DEFAULT_CONNECTION = "udpout:127.0.0.1:14550"
# Slower than this, a vehicle looks lost to the bridge (its loss timeout is 0.5 s) and
# the 1 Hz heartbeat, sent with a sample, would come late.
MIN_RATE_HZ = 2.0
MAX_RATE_HZ = 10_000.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("connection", nargs="?", default=DEFAULT_CONNECTION, metavar="CONNECTION",
                   help=f"pymavlink connection to send on (default {DEFAULT_CONNECTION})")
    p.add_argument("--profile", default="circuit", metavar="NAME",
                   help=f"the flight: {', '.join(PROFILES)} (default circuit)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help="samples per second (default 50)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="seconds of flight, then stop (default: until Ctrl-C)")
    p.add_argument("--system-id", type=int, default=1, metavar="ID",
                   help="MAVLink system id (default 1)")
    p.add_argument("--component-id", type=int, default=1, metavar="ID",
                   help="MAVLink component id (default 1, the autopilot)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign every packet with this key (32 raw bytes or 64 hex digits)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND",
                   help=f"mix in this bad input (repeatable): {', '.join(FAULTS)}")
    p.add_argument("--fault-rate", type=float, default=2.0, metavar="HZ",
                   help="bad packets per second with --fault (default 2)")
    p.add_argument("--quaternion", action="store_true",
                   help="send ATTITUDE_QUATERNION instead of ATTITUDE")
    p.add_argument("--no-imu", action="store_true",
                   help="no HIGHRES_IMU: the bridge then derives the force from velocity")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="turbulence and faults (default 1)")


def _check(args: argparse.Namespace) -> None:
    """Every argument, before a socket is opened."""
    if args.profile not in PROFILES:
        raise InputError(f"--profile {args.profile!r}: unknown; use one of {', '.join(PROFILES)}")
    if not (math.isfinite(args.rate) and MIN_RATE_HZ <= args.rate <= MAX_RATE_HZ):
        raise InputError(f"--rate {args.rate!r}: must be a number of samples per second "
                         f"in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}]")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration!r}: must be a finite number of seconds > 0 "
                         "(leave it out to run until Ctrl-C)")
    for flag, value in (("--system-id", args.system_id), ("--component-id", args.component_id)):
        if not 1 <= value <= 255:
            raise InputError(f"{flag} {value}: must be in 1..255")
    unknown = [f for f in args.fault if f not in FAULTS]
    if unknown:
        raise InputError(f"--fault {unknown[0]!r}: unknown; use any of {', '.join(FAULTS)}")
    if not (math.isfinite(args.fault_rate) and args.fault_rate >= 0):
        raise InputError(f"--fault-rate {args.fault_rate!r}: must be a finite number ≥ 0 "
                         "per second")
    parse_connection(args.connection)


def _messages(report: PublishReport, args: argparse.Namespace) -> str:
    parts = [f"{report.heartbeats} HEARTBEAT",
             f"{report.samples} {'ATTITUDE_QUATERNION' if args.quaternion else 'ATTITUDE'}"]
    if not args.no_imu:
        parts.append(f"{report.samples} HIGHRES_IMU")
    parts.append(f"{report.positions} LOCAL_POSITION_NED")
    if args.fault:
        parts.append(f"{report.faults} bad packets")
    return ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    _check(args)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    flight = Flight(PROFILES[args.profile], seed=args.seed)
    flag = StopFlag()
    try:
        sender = MotionSender(args.connection, system_id=args.system_id,
                              component_id=args.component_id, signing_key=key)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot open MAVLink connection {args.connection!r}: {exc}") from None
    with sender, stop_on_signals(flag):
        report = publish(sender, flight, rate_hz=args.rate, duration_s=args.duration,
                         faults=args.fault, fault_rate_hz=args.fault_rate,
                         quaternion=args.quaternion, imu=not args.no_imu,
                         position_rate_hz=min(POSITION_RATE_HZ, args.rate), seed=args.seed,
                         stop=lambda: flag.reason)
    for line in summary_lines(report, args):
        print(line)
    return 0


def summary_lines(report: PublishReport, args: argparse.Namespace) -> list[str]:
    end = f"stopped by {report.stopped_by}" if report.stopped_by else "done"
    lines = [
        f"feed-sim {report.profile} to {args.connection}: {report.samples} samples at "
        f"{report.rate_hz:g} Hz, {report.flight_s:.1f} s of flight ({end})",
        f"  {'sent':<10} {_messages(report, args)}"
        f"{'; signed' if args.signing_key else ''}",
        f"  {'phases':<10} {report.phases_line()}",
    ]
    if report.skipped:
        lines.append(f"  {'skipped':<10} {report.skipped} deadlines (fell over "
                     "1 s behind)")
    return lines
