"""``stewart-hil feed-sim``: publish a scripted flight over MAVLink, as a vehicle would.

For demos and tests of ``stewart-hil follow`` without a flight simulator: the
profile (``hil.mavlink.flights``) is flown in real time at ``--rate`` Hz on
absolute deadlines and sent as a fixed-wing autopilot (system 1, component 1
by default): HEARTBEAT at 1 Hz, ATTITUDE (or ATTITUDE_QUATERNION) and
HIGHRES_IMU per sample, LOCAL_POSITION_NED at 10 Hz. ``--fault`` mixes in bad
packets that the bridge must drop.

``--like ardupilot`` and ``--like px4`` behave instead as those autopilots' SITLs
do on their ground-station links (:mod:`hil.mavlink.vehiclelike`): ArduPilot serves
a TCP port and streams only what it is asked for, PX4 sends its default streams
over UDP and changes them on request; ``--reboot-at`` and ``--silent`` make either
misbehave the ways a real one does.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from hil.commands.inputs import output_file
from hil.errors import InputError
from hil.mavlink import vehiclelike as vl
from hil.mavlink.feed import parse_connection
from hil.mavlink.flights import Flight
from hil.mavlink.profiles import PROFILES
from hil.mavlink.publish import (
    POSITION_RATE_HZ,
    LikeReport,
    PublishReport,
    publish,
    publish_like,
)
from hil.mavlink.sender import FAULTS, MotionSender, TcpServerLink
from hil.mavlink.signing import load_signing_key
from hil.stopflag import StopFlag, stop_on_signals

DEFAULT_CONNECTION = "udpout:127.0.0.1:14550"
LIKES = ("default", "ardupilot", "px4")
# Each autopilot's SITL link: the only connection form it takes, and the default.
LIKE_CONNECTIONS = {
    "ardupilot": ("tcpin:", "tcpin:127.0.0.1:5760", "SITL's TCP port 5760"),
    "px4": ("udpout:", "udpout:127.0.0.1:14550", "SITL's UDP 18570 → 14550"),
}
DEFAULT_RATE_HZ = 50.0
DEFAULT_FAULT_RATE_HZ = 2.0
# The options of the scripted stream alone; an autopilot streams at the rates asked.
_DEFAULT_ONLY = ("--rate", "--quaternion", "--no-imu", "--fault", "--fault-rate")
_LIKE_ONLY = ("--reboot-at", "--silent", "--hil-state")
# Slower than this, a vehicle looks lost to the bridge (its loss timeout is 0.5 s) and
# the 1 Hz heartbeat, sent with a sample, would come late.
MIN_RATE_HZ = 2.0
MAX_RATE_HZ = 10_000.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("connection", nargs="?", default=None, metavar="CONNECTION",
                   help=f"pymavlink connection to send on (default {DEFAULT_CONNECTION}; "
                   f"--like ardupilot: {LIKE_CONNECTIONS['ardupilot'][1]}, "
                   f"--like px4: {LIKE_CONNECTIONS['px4'][1]})")
    p.add_argument("--like", default="default", metavar="AUTOPILOT",
                   help="behave as: default (the scripted stream), ardupilot (SITL's TCP "
                   "port, streams only what is asked), px4 (SITL's UDP link, its default "
                   "streams, changed on request)")
    p.add_argument("--profile", default="circuit", metavar="NAME",
                   help=f"the flight: {', '.join(PROFILES)} (default circuit)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help=f"samples per second (default {DEFAULT_RATE_HZ:g}; --like default only)")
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
    p.add_argument("--fault-rate", type=float, default=None, metavar="HZ",
                   help=f"bad packets per second with --fault (default {DEFAULT_FAULT_RATE_HZ:g})")
    p.add_argument("--quaternion", action="store_true",
                   help="send ATTITUDE_QUATERNION instead of ATTITUDE")
    p.add_argument("--no-imu", action="store_true",
                   help="no HIGHRES_IMU: the bridge then derives the force from velocity")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="turbulence and faults (default 1)")
    p.add_argument("--reboot-at", type=float, default=None, metavar="S",
                   help=f"--like ardupilot/px4: reboot S seconds in: silent "
                   f"{vl.REBOOT_SILENCE_S:g} s, boot time from 0, every request forgotten "
                   "(ArduPilot: the TCP connection closes)")
    p.add_argument("--silent", action="store_true",
                   help="--like ardupilot/px4: HEARTBEAT only, never streams, never answers")
    p.add_argument("--hil-state", action="store_true",
                   help=f"--like px4: also HIL_STATE_QUATERNION at {vl.PX4_HIL_STATE_HZ:g} Hz, "
                   "as SIH's display link sends it")
    p.add_argument("--report", metavar="FILE",
                   help="also write what was sent (and, --like, asked) as JSON")


def _given(args: argparse.Namespace, flag: str) -> bool:
    value = getattr(args, flag.lstrip("-").replace("-", "_"))
    return value not in (None, False, [])


def _check(args: argparse.Namespace) -> None:
    """Every argument, before a socket is opened; fills in the defaults that depend
    on --like (connection, rate, fault rate)."""
    if args.like not in LIKES:
        raise InputError(f"--like {args.like!r}: unknown; use one of {', '.join(LIKES)}")
    if args.like == "default":
        for flag in _LIKE_ONLY:
            if _given(args, flag):
                raise InputError(f"{flag}: only with --like ardupilot or --like px4")
        if args.connection is None:
            args.connection = DEFAULT_CONNECTION
        if args.rate is None:
            args.rate = DEFAULT_RATE_HZ
        if args.fault_rate is None:
            args.fault_rate = DEFAULT_FAULT_RATE_HZ
    else:
        for flag in _DEFAULT_ONLY:
            if _given(args, flag):
                raise InputError(f"{flag}: only with --like default; {args.like} streams what "
                                 "it is asked for, at the rate asked (MAV_CMD_SET_MESSAGE_INTERVAL)")
        if args.hil_state and args.like != "px4":
            raise InputError("--hil-state: only with --like px4 (SIH's display link)")
        prefix, default, what = LIKE_CONNECTIONS[args.like]
        if args.connection is None:
            args.connection = default
        if not args.connection.strip().startswith(prefix):
            raise InputError(f"--like {args.like} takes {prefix}HOST:PORT as {what} does "
                             f"(e.g. {default}), not {args.connection!r}")
        if args.reboot_at is not None and not (math.isfinite(args.reboot_at)
                                               and args.reboot_at > 0):
            raise InputError(f"--reboot-at {args.reboot_at!r}: must be a finite number of "
                             "seconds > 0")
    if args.profile not in PROFILES:
        raise InputError(f"--profile {args.profile!r}: unknown; use one of {', '.join(PROFILES)}")
    if args.rate is not None and not (math.isfinite(args.rate)
                                      and MIN_RATE_HZ <= args.rate <= MAX_RATE_HZ):
        raise InputError(f"--rate {args.rate!r}: must be a number of samples per second "
                         f"in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}]")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration!r}: must be a finite number of seconds > 0 "
                         "(leave it out to run until Ctrl-C)")
    if args.reboot_at is not None and args.duration is not None and args.reboot_at >= args.duration:
        raise InputError(f"--reboot-at {args.reboot_at:g}: must come before the end "
                         f"(--duration {args.duration:g})")
    for flag, value in (("--system-id", args.system_id), ("--component-id", args.component_id)):
        if not 1 <= value <= 255:
            raise InputError(f"{flag} {value}: must be in 1..255")
    unknown = [f for f in args.fault if f not in FAULTS]
    if unknown:
        raise InputError(f"--fault {unknown[0]!r}: unknown; use any of {', '.join(FAULTS)}")
    if args.fault_rate is not None and not (math.isfinite(args.fault_rate)
                                            and args.fault_rate >= 0):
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
    report_file = output_file(args.report, "--report") if args.report else None
    if args.like != "default":
        return _run_like(args, key, report_file)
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
    if report_file is not None:
        report_file.write_text(json.dumps({
            "like": "default", "profile": report.profile, "connection": args.connection,
            "rate_hz": report.rate_hz, "flight_s": round(report.flight_s, 3),
            "stopped_by": report.stopped_by, "samples": report.samples,
            "heartbeats": report.heartbeats, "positions": report.positions,
            "faults": report.faults, "skipped": report.skipped,
            "phases": [{"t_s": round(t, 3), "phase": n} for t, n in report.phases],
        }, indent=2) + "\n")
    return 0


def _run_like(args: argparse.Namespace, key: bytes | None, report_file: Path | None) -> int:
    flight = Flight(PROFILES[args.profile], seed=args.seed)
    vehicle = vl.VehicleLike(args.like, system_id=args.system_id,
                             component_id=args.component_id, silent=args.silent,
                             hil_state=args.hil_state, reboot_at_s=args.reboot_at)
    flag = StopFlag()
    connection: str = args.connection
    try:
        if args.like == "ardupilot":
            host, _, port = connection.strip().split(":", 1)[1].rpartition(":")
            link = TcpServerLink(host, int(port))
            # The port actually bound: tcpin:HOST:0 takes a free one.
            connection = f"tcpin:{link.host}:{link.port}"
            where = f"listening on {connection}"
            sender = MotionSender(link, system_id=args.system_id,
                                  component_id=args.component_id, signing_key=key)
        else:
            where = f"sending to {connection}"
            sender = MotionSender(connection, system_id=args.system_id,
                                  component_id=args.component_id, signing_key=key)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot open MAVLink connection {args.connection!r}: {exc}") from None
    # At once, so whoever waits for the port (a test, a script) knows where it is.
    print(f"feed-sim {args.profile} as {args.like}: {where}", flush=True)
    with sender, stop_on_signals(flag):
        report = publish_like(sender, vehicle, flight, duration_s=args.duration,
                              stop=lambda: flag.reason)
    for line in like_summary_lines(report, connection, signed=key is not None):
        print(line)
    if report_file is not None:
        report_file.write_text(json.dumps({
            "profile": report.profile, "connection": connection,
            "flight_s": round(report.flight_s, 3), "stopped_by": report.stopped_by,
            "connections": report.connections, "dropped": report.dropped,
            "phases": [{"t_s": round(t, 3), "phase": n} for t, n in report.phases],
            **report.vehicle,
        }, indent=2) + "\n")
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


MAX_REQUEST_LINES = 20


def like_summary_lines(report: LikeReport, connection: str, *, signed: bool = False) -> list[str]:
    """What was asked (each request, its answer) and, per message, the rate asked,
    the rate at the end and how many were sent."""
    v = report.vehicle
    end = f"stopped by {report.stopped_by}" if report.stopped_by else "done"
    lines = [f"feed-sim {report.profile} as {report.like} on {connection}: "
             f"{report.flight_s:.1f} s of flight ({end}){'; signed' if signed else ''}"]
    link = []
    if report.connections is not None:
        link.append(f"{report.connections} ground station connection"
                    f"{'' if report.connections == 1 else 's'}")
    for t in v["reboots_s"]:
        link.append(f"rebooted at {t:.1f} s (silent {vl.REBOOT_SILENCE_S:g} s, boot time "
                    "from 0, requests forgotten)")
    if v["silent"]:
        link.append("--silent: HEARTBEAT only, nothing answered")
    if report.dropped:
        link.append(f"{report.dropped} packet{'' if report.dropped == 1 else 's'} not taken "
                    "by the link (no ground station connected, or one not reading)")
    if v["ignored"]:
        link.append(f"{v['ignored']} requests ignored (silent, rebooting or for another "
                    "system)")
    if link:
        lines.append(f"  {'link':<10} " + "; ".join(link))
    requests = v["requests"]
    lines.append(f"  {'asked':<10} " + (f"{len(requests)} requests" if requests else "nothing"))
    for r in requests[:MAX_REQUEST_LINES]:
        rate = r["rate_hz"]
        asked = "" if rate is None else (" off" if rate == 0 else f" {rate:g} Hz")
        subject = f" {r['subject']}" if r["subject"] else ""
        lines.append(f"    {r['t_s']:7.2f} s  {r['request']}{subject}{asked}: {r['result']}")
    if len(requests) > MAX_REQUEST_LINES:
        lines.append(f"    … {len(requests) - MAX_REQUEST_LINES} more (all in --report)")
    lines.append(f"  {'message':<22} {'asked':>9} {'at end':>9} {'sent':>8}")
    for name, m in v["messages"].items():
        asked_hz = m["asked_hz"]
        asked_text = "-" if asked_hz is None else ("off" if asked_hz == 0 else f"{asked_hz:g} Hz")
        now_text = "off" if m["rate_hz"] == 0 else f"{m['rate_hz']:g} Hz"
        lines.append(f"  {name:<22} {asked_text:>9} {now_text:>9} {m['sent']:>8}")
    lines.append(f"  {'phases':<10} {report.phases_line()}")
    return lines
