"""``stewart-hil servos``: virtual CiA 402 drives (the firmware's C core) on a CAN bus.

Runs until SIGINT/SIGTERM (or ``--duration``); exit 0, or 5 if the bus cannot
be opened. With ``--interface virtual`` only this process sees the bus, so use
a real interface (socketcan, slcan, pcan, ...) to serve another process.
"""

from __future__ import annotations

import argparse

from hil.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--interface", default="socketcan", help="python-can interface (default socketcan)")
    parser.add_argument("--channel", default="vcan0", help="python-can channel (default vcan0)")
    parser.add_argument("--bitrate", type=int, default=None, help="bit/s, for interfaces that set it")
    parser.add_argument("--nodes", default="1-6", help="node ids, e.g. 1-6 or 1,3,5 (default 1-6)")
    parser.add_argument("--tick-ms", type=float, default=1.0, help="drive time step (default 1 ms)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until interrupted)")


def run(args: argparse.Namespace) -> int:
    from firmware_proto.group import parse_nodes
    from firmware_proto.servos import open_bus, run_servos

    try:
        nodes = parse_nodes(args.nodes)
    except ValueError as exc:
        raise InputError(f"--nodes: {exc}") from exc
    if not 0.1 <= args.tick_ms <= 100:
        raise InputError(f"--tick-ms must be 0.1..100, not {args.tick_ms}")
    bus = open_bus(args.interface, args.channel, args.bitrate)
    line = (f"stewart-hil servos: nodes {args.nodes} on {args.interface}:{args.channel}"
            + (f" at {args.bitrate} bit/s" if args.bitrate else ""))
    try:
        return run_servos(bus, nodes, duration_s=args.duration, tick_s=args.tick_ms / 1000.0,
                          on_ready=lambda: print(line, flush=True))
    finally:
        bus.shutdown()
