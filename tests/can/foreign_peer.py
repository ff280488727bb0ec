"""Run foreign drives (tests/can/foreign_drive.py) in their own process.

    python tests/can/foreign_peer.py --interface udp_multicast --channel 239.74.163.2 --nodes 21-26 \\
        [--encoder absolute|incremental] [--start-stroke M[,M...]] [--warn-after-syncs N] \\
        [--duration S] [--report FILE.json] [--tick-ms 1]
    python -m tests.can.foreign_peer ...        (the same)

Prints one line once the drives are on the bus (a harness waits for it), runs until the duration
ends or SIGTERM/SIGINT, writes the drives' report as JSON and exits 0.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

# tests/ has no __init__.py, so mypy names the sibling module "foreign_drive"; a script path has
# this directory as sys.path[0] and imports it under that name too, python -m under its package.
if TYPE_CHECKING or not __package__:
    from foreign_drive import ForeignDrives, ForeignParams
else:
    from tests.can.foreign_drive import ForeignDrives, ForeignParams


def parse_nodes(text: str) -> list[int]:
    """'21-26', '21,23,25' or a mix such as '1-3,7'."""
    nodes: list[int] = []
    for part in text.split(","):
        first, _, last = part.strip().partition("-")
        nodes += range(int(first), int(last or first) + 1)
    if not nodes or len(set(nodes)) != len(nodes) or not all(1 <= n <= 127 for n in nodes):
        raise argparse.ArgumentTypeError(f"bad node list {text!r}")
    return nodes


def nodes_label(nodes: list[int]) -> str:
    contiguous = nodes == list(range(nodes[0], nodes[0] + len(nodes)))
    if contiguous and len(nodes) > 1:
        return f"{nodes[0]}-{nodes[-1]}"
    return ",".join(str(n) for n in nodes)


def parse_strokes(text: str | None, count: int) -> list[float | None]:
    """One stroke for all legs, or one per leg."""
    if text is None:
        return [None] * count
    values: list[float | None] = [float(v) for v in text.split(",")]
    if len(values) == 1:
        return values * count
    if len(values) != count:
        raise SystemExit(f"--start-stroke: {len(values)} values for {count} nodes")
    return values


def build_params(args: argparse.Namespace) -> list[ForeignParams]:
    nodes: list[int] = args.nodes
    params = []
    for node, stroke in zip(nodes, parse_strokes(args.start_stroke, len(nodes)), strict=True):
        extra: dict[str, Any] = {} if stroke is None else {"start_stroke_m": stroke}
        params.append(ForeignParams(node_id=node, encoder=args.encoder,
                                    warn_after_syncs=args.warn_after_syncs, **extra))
    return params


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--interface", required=True, help="python-can interface, e.g. udp_multicast, virtual")
    ap.add_argument("--channel", required=True)
    ap.add_argument("--nodes", required=True, type=parse_nodes, help="e.g. 21-26")
    ap.add_argument("--encoder", choices=("absolute", "incremental"), default="incremental")
    ap.add_argument("--start-stroke", help="metres, one for all or one per node (comma separated)")
    ap.add_argument("--warn-after-syncs", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: until a signal)")
    ap.add_argument("--report", type=Path, default=None, help="JSON report written at the end")
    ap.add_argument("--tick-ms", type=float, default=1.0)
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    done = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    drives = ForeignDrives(build_params(args), interface=args.interface, channel=args.channel,
                           tick_s=args.tick_ms / 1000.0)
    drives.start()
    try:
        print(f"foreign drives up: nodes {nodes_label(args.nodes)} on {args.interface}:{args.channel}",
              flush=True)
        done.wait(args.duration)
    finally:
        drives.stop()
    if args.report is not None:
        args.report.write_text(json.dumps(drives.report(), indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
