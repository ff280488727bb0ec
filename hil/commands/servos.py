"""``stewart-hil servos``: virtual CiA 402 drives (the firmware's C core) on a CAN bus.

Runs until SIGINT/SIGTERM (or ``--duration``); exit 0, or 5 if the bus cannot
be opened. With ``--interface virtual`` only this process sees the bus, so use
a real interface (socketcan, slcan, pcan, ...) to serve another process.
``--twin``: the drives move the PyBullet twin of the ``--config`` platform
instead of six independent lead-screw models. ``--report FILE``: at exit, the
drives' states and error codes (and the twin's peak loads) as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import TYPE_CHECKING, Any

from hil import realtime
from hil.commands.inputs import config_and_platform, output_file
from hil.commands.runcli import add_realtime_argument
from hil.errors import InputError

if TYPE_CHECKING:
    from hil.config import Config
    from hil.geometry import Platform


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--interface", default="socketcan", help="python-can interface (default socketcan)")
    parser.add_argument("--channel", default="vcan0", help="python-can channel (default vcan0)")
    parser.add_argument("--bitrate", type=int, default=None, help="bit/s, for interfaces that set it")
    parser.add_argument("--nodes", default="1-6", help="node ids, e.g. 1-6 or 1,3,5 (default 1-6)")
    parser.add_argument("--tick-ms", type=float, default=1.0, help="drive time step (default 1 ms)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until interrupted)")
    parser.add_argument("--twin", action="store_true",
                        help="the six drives move the PyBullet twin (needs nodes of six legs)")
    parser.add_argument("--report", metavar="FILE", help="write the drives' final states as JSON")
    add_realtime_argument(parser)


def run(args: argparse.Namespace) -> int:
    return serve(args, *config_and_platform(args))


def serve(args: argparse.Namespace, config: Config, platform: Platform) -> int:
    """The command with its configuration already loaded (the CAN bench passes its own)."""
    from firmware_proto.group import parse_nodes  # lazy: drive-core
    from firmware_proto.servos import open_bus, run_servos  # lazy: python-can
    from hil.canmaster.bus import check_bitrate  # lazy: python-can
    from hil.canmaster.echo import ECHOING_INTERFACES, EchoDroppingBus  # lazy: python-can
    from hil.canmaster.plants import make_plant, servo_calibration  # lazy: drive-core

    try:
        nodes = parse_nodes(args.nodes)
    except ValueError as exc:
        raise InputError(f"--nodes: {exc}") from exc
    if not 0.1 <= args.tick_ms <= 100:
        raise InputError(f"--tick-ms must be 0.1..100, not {args.tick_ms}")
    if args.twin and len(nodes) != 6:
        raise InputError(f"--twin: the twin has six legs; --nodes {args.nodes} names {len(nodes)}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration}: must be a finite number of seconds > 0")
    if args.bitrate is not None:
        check_bitrate(args.bitrate)
    report = output_file(args.report, "--report") if args.report else None
    plant = make_plant(config, platform, twin=args.twin, n_axes=len(nodes))
    rt = realtime.enter(args.rt_priority)  # before the drives' thread starts
    bus = open_bus(args.interface, args.channel, args.bitrate)
    if args.interface in ECHOING_INTERFACES:
        # The group hands each drive's frames to the others itself: an echo of them from
        # the interface would reach every drive once more.
        bus = EchoDroppingBus(bus)
    line = (f"stewart-hil servos: nodes {args.nodes} on {args.interface}:{args.channel}"
            + (f" at {args.bitrate} bit/s" if args.bitrate else "")
            + (" moving the twin" if args.twin else ""))
    started = time.monotonic()

    def write_report(group: Any, gc_pauses: dict[str, Any]) -> None:
        if report is not None:
            rep = final_report(group, time.monotonic() - started)
            rep["realtime"] = rt
            rep["gc"] = gc_pauses
            report.write_text(json.dumps(rep, indent=2) + "\n")

    try:
        return run_servos(bus, nodes, duration_s=args.duration, tick_s=args.tick_ms / 1000.0,
                          on_ready=lambda: print(line, flush=True), plant=plant,
                          servo=servo_calibration(config), on_stop=write_report)
    finally:
        bus.shutdown()
        close = getattr(plant, "close", None)
        if close is not None:
            close()


def final_report(group: Any, uptime_s: float) -> dict[str, Any]:
    """The drives as they ended: state, error code (0x603F), pulse and load per node; the twin's."""
    out: dict[str, Any] = {
        "uptime_s": uptime_s,
        "frames_in": group.frames_in,
        "send_errors": group.send_errors,
        "tick_late_max_ms": 1000.0 * group.late_max_s,
        # CLOCK_MONOTONIC when due, and ms late: beside the host probe's stalls
        "late_ticks": [[round(t, 6), round(1000.0 * late, 3)] for t, late in group.late_events],
        # the slowest tick's work: all, then the drives', the plant's, sending
        "slowest_advance_ms": [round(1000.0 * v, 3) for v in group.slowest_advance],
        "deliver_max_ms": 1000.0 * group.deliver_max_s,
        # frames that came after this thread was held and brought the plant up to them
        "caught_up": group.caught_up,
        # state, error code, pulse, and the leg's load as the drive last read it
        "nodes": {str(n): {k: v for k, v in d.report().items() if k != "node"}
                  for n, d in group.drives.items()},
        "positions_m": group.plant.positions_m(),
    }
    twin = getattr(group.plant, "twin", None)
    if twin is not None:
        out["twin"] = {"max_constraint_gap_m": group.plant.max_gap_m,
                       "peak_force_n": group.plant.peak_force_n, "force_limit_n": twin.max_force_n,
                       "saturated_steps": group.plant.saturated_steps, "time_s": twin.time_s}
    return out
