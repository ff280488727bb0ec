"""The run commands' command line (``run``, ``demo``, ``follow``): backend and real-time
options, the tick rate, the progress line, the summary table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from hil.backends import REGISTRY
from hil.canmaster.bus import parse_can_opts
from hil.config import Config
from hil.errors import EXIT_BACKEND, EXIT_USAGE, BackendError, InputError
from hil.scheduler import check_rate

SUMMARY_ROWS: tuple[tuple[str, str, str], ...] = (
    ("ticks", "ticks", "{:d}"),
    ("duration_s", "duration", "{:.2f} s"),
    ("rate_hz", "rate", "{:g} Hz"),
    ("late_p99_ms", "late p99", "{:.3f} ms"),
    ("late_max_ms", "late max", "{:.3f} ms"),
    ("overruns", "overruns", "{:d}"),
    ("max_err_mm", "max error", "{:.3f} mm"),
    ("max_err_deg", "max error", "{:.3f}°"),
    ("limit_violations", "limit violations", "{:d}"),
    ("peak_leg_speed_m_s", "peak leg speed", "{:.3f} m/s"),
    ("peak_leg_force_n", "peak leg force", "{:.1f} N"),
    ("peak_leg_force_model_n", "peak force (model)", "{:.1f} N"),
)


def tick_rate(args: argparse.Namespace, config: Config) -> float:
    """--rate if given (0 is a bad rate, not "the default"), else [scheduler] rate_hz."""
    return check_rate(config.scheduler.rate_hz if args.rate is None else float(args.rate))


def add_backend_arguments(p: argparse.ArgumentParser, default_backend: str = "mirror") -> None:
    p.add_argument("--backend", choices=list(REGISTRY), default=default_backend,
                   help=f"what moves the legs (default {default_backend})")
    p.add_argument("--rate", type=float, metavar="HZ", help="tick rate (default: [scheduler] rate_hz)")
    p.add_argument("--clock", choices=["wall", "sim"], default="wall",
                   help="wall: real time; sim: stepped, faster than real time, same results")
    p.add_argument("--out", metavar="DIR", help="write telemetry.csv and summary.json here")
    p.add_argument("--telemetry", choices=["full", "slim"], default="full",
                   help="slim: time, lateness, phase and the strokes sent only (long soaks)")
    g = p.add_argument_group("can backend")
    g.add_argument("--interface", help="python-can interface (default: [can] interface)")
    g.add_argument("--channel", help="python-can channel")
    g.add_argument("--bitrate", type=int, help="bit/s")
    g.add_argument("--can-log", metavar="FILE",
                   help="record all CAN traffic (.asc, .blf, .log; default with --out: "
                        "DIR/can.log; 'none': no record)")
    g.add_argument("--drives", choices=["inprocess", "external"], default=None,
                   help="inprocess: start six virtual drives on the bus (default for virtual)")
    g.add_argument("--twin", action="store_true", help="the virtual drives' plant is the twin")
    g.add_argument("--can-opt", action="append", metavar="KEY=VALUE", dest="can_opt",
                   help="an option passed to python-can's Bus as it is (repeatable), e.g. "
                        "--can-opt fd=true or a PCAN device_id")
    s = p.add_argument_group("sim backend")
    s.add_argument("--gui", action="store_true", help="open PyBullet's window")
    s.add_argument("--snapshot", action="store_true", help="write a PNG of the twin at the end")
    p.add_argument("--limits-scale", type=float, metavar="S",
                   help="the planner's speed, acceleration and jerk limits times S in (0, 1]: "
                        "a first run on new hardware at e.g. 0.25")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_realtime_argument(p)


def add_realtime_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run at SCHED_FIFO priority N with memory locked (default 0: normal "
                        "scheduling); needs root or CAP_SYS_NICE")


def backend_options(args: argparse.Namespace, out_dir: str | None) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "can_log", "drives"):
        v = getattr(args, key, None)
        if v is not None:
            opts[key] = v
    if getattr(args, "backend", None) == "can":
        # Every run with an output folder keeps its traffic, so a run that went wrong
        # can be replayed (python -m can.player) without having been asked for first.
        if opts.get("can_log") is None and out_dir:
            opts["can_log"] = str(Path(out_dir) / "can.log")
        if str(opts.get("can_log", "")).lower() == "none":
            del opts["can_log"]
    if getattr(args, "can_opt", None):
        opts["can_opts"] = parse_can_opts(args.can_opt)
    if getattr(args, "twin", False):
        opts["twin"] = True
    if getattr(args, "gui", False):
        opts["gui"] = True
    if getattr(args, "snapshot", False) and out_dir:
        opts["snapshot_dir"] = out_dir
    opts["clock"] = args.clock
    return opts


class Progress:
    """A status line on a terminal (≤ 5 updates/s); every 25 % otherwise."""

    def __init__(self, label: str, quiet: bool = False) -> None:
        self.label = label
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last = 0.0
        self._quarter = -1

    def __call__(self, t_s: float, total_s: float | None, phase: str) -> None:
        if self.quiet:
            return
        if self.tty:
            now = time.monotonic()
            if now - self._last < 0.2:
                return
            self._last = now
            total = f"/{total_s:6.1f}" if total_s else ""
            frac = t_s / total_s if total_s else 0.0
            bar = ("#" * int(20 * frac)).ljust(20) if total_s else ""
            sys.stderr.write(f"\r{self.label:>10} [{bar}] t={t_s:6.1f}{total} s  {phase:<8}")
            sys.stderr.flush()
        elif total_s:
            q = int(4 * t_s / total_s)
            if q > self._quarter:
                self._quarter = q
                print(f"{self.label}: {min(100, 25 * q)} % (t = {t_s:.1f} s, {phase})",
                      file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.tty and not self.quiet:
            sys.stderr.write("\n")


def raise_if_refused(summary: dict[str, Any], exit_code: int) -> None:
    """A run that never ticked: refused at connect for bad input (a rate the bus cannot
    carry, a bad channel) or a backend that could not be brought up (no drives answer, no
    such interface). Its one line, as an error, rather than a table of zeros; the
    summary.json already written keeps the details."""
    faults = summary.get("faults") or []
    if summary.get("ticks") != 0 or not faults:
        return
    if exit_code == EXIT_USAGE:
        raise InputError(str(faults[0]))
    if exit_code == EXIT_BACKEND:
        raise BackendError(str(faults[0]))


def format_summary(summary: dict[str, Any]) -> list[str]:
    lines = []
    for key, label, fmt in SUMMARY_ROWS:
        v = summary.get(key)
        text = "n/a" if v is None else fmt.format(v)
        lines.append(f"  {label:<20} {text}")
    phases = summary.get("max_err_by_phase") or {}
    if phases:
        lines.append(f"  {'error by phase':<20} " + ", ".join(
            f"{name} {v['mm']:.3f} mm / {v['deg']:.3f}°" for name, v in phases.items()))
    saturated = summary.get("force_saturated_ticks") or 0
    if saturated:
        # Not a fault (the run went on), but never silent: the legs could not hold the command.
        lines.append(f"  {'SATURATED':<20} {saturated:d} ticks at the "
                     f"{summary.get('force_limit_n', 0.0):.0f} N actuator limit: the platform "
                     f"sagged off the command (max error above)")
    for f in summary.get("faults", []):
        lines.append(f"  fault: {f}")
    for e in summary.get("events", []):
        lines.append(f"  event: {e}")
    backend = summary.get("backend_summary") or {}
    for w in backend.get("warnings", []):
        lines.append(f"  warning: {w}")
    for e in backend.get("events", []):
        if e.startswith("node ") and ("EMCY warning" in e or "warning bit" in e):
            lines.append(f"  warning: {e}")
    return lines
