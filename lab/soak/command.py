"""``stewart-hil soak``: long runs of the whole chain; limits, setpoint accounting, memory, lateness."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from hil import realtime
from hil.commands.inputs import config_and_platform, output_dir
from hil.errors import EXIT_FAULT, EXIT_OK, InputError
from hil.scheduler import check_rate
from lab import results as results_file
from lab.soak import report as soakreport
from lab.soak.run import part_timeout_s, plan_parts, run_part, soak_ok
from lab.soak.wall import run_wall_part


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds per stepped part")
    p.add_argument("--sim-rate", type=float, default=1000.0, help="rate of the twin-only part (Hz)")
    p.add_argument("--can-rate", type=float, help="rate of the drives part (default: the highest "
                   "the bus budget allows, ≤ 1 kHz)")
    p.add_argument("--wall-s", type=float, default=600.0, help="wall-clock seconds (spiral + feed)")
    p.add_argument("--wall-rate", type=float, default=50.0, help="rate of the wall-clock parts (Hz)")
    p.add_argument("--hour-s", type=float, default=3600.0,
                   help="wall-clock seconds of the follow part on feed-sim's circuit (default an hour)")
    p.add_argument("--only", metavar="A,B",
                   help="parts: sim-can, sim-twin, wall-spiral, wall-follow, wall-follow-hour")
    p.add_argument("--out", default="out/soak", help="output directory")
    p.add_argument("--results", metavar="FILE.md",
                   help="rewrite the soak table in this Markdown file (docs/results.md: the "
                        "block 'soak', or 'soak --only A,B' for some parts)")
    p.add_argument("--table", nargs="+", metavar="SOAK_JSON",
                   help="run nothing: print the soak table (docs/results.md) from these soak.json files")
    p.add_argument("--rt-priority", type=int, default=50, metavar="N",
                   help="wall-clock parts: the master at SCHED_FIFO N, the drives at N+1, where "
                        "permitted (default 50; 0: normal scheduling)")


def _row(r: dict[str, Any]) -> str:
    wire = r.get("wire")
    w = "n/a" if wire is None else ("ok" if wire["ok"] else
                                    f"lost {wire['lost']} dup {wire['duplicated']} wrong {wire['wrong']}")
    def f(key: str, fmt: str) -> str:
        v = r.get(key)
        return "n/a" if v is None else fmt.format(v)
    return (f"{r['part']:<12} exit {r['exit_code']!s:<3} ticks {f('ticks', '{:d}'):>8}  "
            f"sim {f('duration_s', '{:.0f}'):>5} s  wall {r['wall_s']:.0f} s  "
            f"late p99 {f('late_p99_ms', '{:.3f}')} ms max {f('late_max_ms', '{:.2f}')} ms  "
            f"overruns {f('overruns', '{:d}')}  violations {f('limit_violations', '{:d}')}  "
            f"wire {w}  RSS {f('rss_start_mb', '{:.1f}')} → {f('rss_end_mb', '{:.1f}')} MB"
            + _drives(r))


def _drives(r: dict[str, Any]) -> str:
    rep = r.get("drives_report")
    if "drives" not in r:
        return ""
    if rep is None:
        return f"\n               drives: {r['drives']}; no report"
    states = "/".join(sorted({n["state"] for n in rep["nodes"].values()}))
    codes = "/".join(sorted({n["error_code"] for n in rep["nodes"].values()}))
    twin = rep.get("twin") or {}
    force = twin.get("peak_force_n")
    return (f"\n               drives: {r['drives']}; ended {states}, codes {codes}; "
            f"RSS {r.get('drives_rss_start_mb', 0):.1f} → {r.get('drives_rss_end_mb', 0):.1f} MB; "
            f"tick late max {rep.get('tick_late_max_ms', float('nan')):.1f} ms"
            + ("" if force is None else f"; twin peak leg force {force:.0f} N, "
               f"{twin.get('saturated_steps')} drive steps at the limit")
            + _host(r))


def _host(r: dict[str, Any]) -> str:
    h = r.get("host")
    if h is None:
        return ""
    line = (f"\n               host: longest wake-up delay {h['worst_ms']:.1f} ms, "
            f"{h['stalls_over_threshold']} over {h['threshold_ms']:g} ms, steal {h['steal_s']:.2f} s")
    for i, stop in enumerate(r.get("host_stops", [])):
        line += (f"\n               stopped after {stop['after_s']:.0f} s in a host stall of "
                 f"{stop['host_stall_ms']:.0f} ms ({stop['fault']})"
                 + ("; went on" if i + 1 < r.get("segments", 1) else ""))
    return line


def run(args: argparse.Namespace) -> int:
    if args.table:
        print(soakreport.table(soakreport.load_parts(args.table)), end="")
        return EXIT_OK
    config, platform = config_and_platform(args)
    if args.results:
        results_file.check(args.results)
    for key in ("sim_s", "sim_rate", "wall_s", "wall_rate", "can_rate", "hour_s"):
        v = getattr(args, key)
        if key == "can_rate" and v is None:
            continue  # the bus budget's highest rate
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{key.replace('_', '-')} {v!r}: must be a finite number > 0")
    for key in ("sim_rate", "wall_rate", "can_rate"):
        v = getattr(args, key)
        if v is not None:
            check_rate(v)  # the scheduler's own range, refused here rather than in a child run
    lo, hi = realtime.priority_range()
    if args.rt_priority and not lo <= args.rt_priority < hi:
        raise InputError(f"--rt-priority {args.rt_priority}: must be 0 (off) or {lo}..{hi - 1}")
    out = output_dir(args.out)
    parts = plan_parts(config, platform, out, sim_s=args.sim_s, sim_rate_hz=args.sim_rate,
                       can_rate_hz=args.can_rate, wall_s=args.wall_s, wall_rate_hz=args.wall_rate,
                       config_path=getattr(args, "config", None), rt_priority=args.rt_priority,
                       hour_s=args.hour_s)
    if args.only:
        wanted = {p.strip() for p in args.only.split(",")}
        unknown = wanted - {p.name for p in parts}
        if unknown:
            raise InputError(f"--only: unknown part {sorted(unknown)[0]!r}; allowed: "
                             f"{', '.join(p.name for p in parts)}")
        parts = [p for p in parts if p.name in wanted]
    results = []
    for part in parts:
        print(f"soak: {part.name} ...", flush=True)
        timeout = part_timeout_s(part, args.sim_s)
        r = run_wall_part(part, timeout) if part.remake is not None else run_part(part, timeout)
        results.append(r)
        print("  " + _row(r), flush=True)
    ok = soak_ok(results)
    (out / "soak.json").write_text(json.dumps({"ok": ok, "parts": results}, indent=2) + "\n")
    (out / "soak.md").write_text(soakreport.table(results))
    if args.results:
        only = "" if not args.only else " --only " + ",".join(p.name for p in parts)
        done = results_file.write_blocks(args.results, {f"soak{only}": [
            results_file.stamp(f"stewart-hil soak{only}"), "",
            *soakreport.table(results).splitlines()]})
        print(f"soak: table written to {done}")
    print(f"soak {'passed' if ok else 'FAILED'}; wrote {out / 'soak.json'} and {out / 'soak.md'}")
    return EXIT_OK if ok else EXIT_FAULT
