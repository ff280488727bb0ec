"""``stewart-hil faults``: inject each fault into a running trajectory and check the reaction."""

from __future__ import annotations

import argparse
import json

from hil.commands.inputs import config_and_platform, output_dir
from hil.errors import EXIT_FAULT, EXIT_OK, InputError
from lab import results as results_file
from lab.faults.base import Result
from lab.faults.harness import (
    SCENARIOS,
    all_ok,
    fmt_limits,
    fmt_time,
    markdown,
    run_scenario,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", metavar="A,B", help=f"scenarios: {', '.join(SCENARIOS)}")
    p.add_argument("--fast", action="store_true",
                   help="only the lockstep scenarios (seconds each; no subprocesses)")
    p.add_argument("--out", default="out/faults", help="output directory")
    p.add_argument("--results", metavar="FILE.md",
                   help="rewrite the faults table in this Markdown file (docs/results.md: the "
                        "block 'faults', or 'faults --only A,B' for a subset)")


def _line(r: Result) -> str:
    ok = "skip" if r.skipped else ("ok" if r.ok else "FAIL")
    return (f"{r.name:<16} {ok:<4} safe in {fmt_time(r.time_to_safe_s):>8}  violations/outside "
            f"{fmt_limits(r):<14} {r.observed}")


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    names = list(SCENARIOS)
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in wanted if n not in SCENARIOS]
        if unknown:
            raise InputError(f"--only: unknown scenario {unknown[0]!r}; allowed: {', '.join(SCENARIOS)}")
        names = wanted
    if args.fast:
        names = [n for n in names if SCENARIOS[n][1]]
    out = output_dir(args.out)
    if args.results:
        results_file.check(args.results)
    results = []
    print(f"{'fault':<16} {'ok':<4} {'time to safe':>16}  {'violations/outside':<33} observed", flush=True)
    for name in names:
        r = run_scenario(name, config, platform, out)
        results.append(r)
        print(_line(r), flush=True)
        for k, v in r.checks.items():
            if not v:
                print(f"{'':<22}failed check: {k}", flush=True)
        if r.skipped:
            print(f"{'':<22}skipped: {r.skipped}", flush=True)
        for why in r.host_reruns:
            print(f"{'':<22}run again after {why}", flush=True)
    ok = all_ok(results)
    (out / "faults.json").write_text(json.dumps({"ok": ok, "scenarios": [r.as_dict() for r in results]},
                                                indent=2) + "\n")
    (out / "faults.md").write_text(markdown(results))
    if args.results:
        only = ("" if names == list(SCENARIOS) else " --only " + ",".join(names))
        done = results_file.write_blocks(args.results, {f"faults{only}": [
            results_file.stamp(f"stewart-hil faults{only}"), "",
            *markdown(results).splitlines()]})
        print(f"faults: table written to {done}")
    ran = [r for r in results if r.skipped is None]
    print(f"faults: {sum(r.ok for r in ran)}/{len(ran)} checked out"
          f"{f', {len(results) - len(ran)} skipped' if len(ran) < len(results) else ''}; "
          f"wrote {out / 'faults.json'} and {out / 'faults.md'}")
    return EXIT_OK if ok else EXIT_FAULT
