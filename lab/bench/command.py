"""``stewart-hil bench``: run benchmark sections, print a table, write JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import platform as host
import time
from typing import Any

from hil.commands.inputs import config_and_platform, output_file
from hil.errors import EXIT_OK, InputError
from lab import results as results_file
from lab.bench import SECTIONS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="FILE", help="write all figures as JSON")
    p.add_argument("--only", metavar="A,B", help=f"sections to run (of {', '.join(SECTIONS)})")
    p.add_argument("--results", metavar="FILE.md",
                   help="rewrite each section's table in this Markdown file (docs/results.md: "
                        "the block 'bench SECTION', with this machine and the date)")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.3f}" if abs(v) < 1e5 else f"{v:,.0f}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    names = list(SECTIONS)
    if args.only:
        names = [n.strip() for n in args.only.split(",")]
        bad = [n for n in names if n not in SECTIONS]
        if bad:
            raise InputError(f"--only: unknown section {bad[0]!r}; allowed: {', '.join(SECTIONS)}")
    path = output_file(args.json, "--json") if args.json else None
    if args.results:
        results_file.check(args.results)
    results: dict[str, Any] = {
        "host": {"python": host.python_version(), "machine": host.machine(),
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S")},
    }
    for name in names:
        try:
            module = importlib.import_module(SECTIONS[name])
        except ModuleNotFoundError as exc:
            print(f"[{name}] not available: {exc}")
            results[name] = {"skipped": str(exc)}
            continue
        print(f"[{name}]", flush=True)
        figures: dict[str, Any] = module.run_bench(config, platform)
        results[name] = figures
        if args.results:
            # Section by section: a later section that fails leaves the earlier ones written.
            done = results_file.write_blocks(args.results, {f"bench {name}": [
                results_file.stamp(f"stewart-hil bench --only {name}"), "",
                *results_file.figures_table(figures)]})
            print(f"  (table written to {done})", flush=True)
        width = max((len(k) for k in figures), default=0)
        for k, v in figures.items():
            if isinstance(v, dict | list):
                v = json.dumps(v)
            print(f"  {k.ljust(width)}  {_fmt(v)}", flush=True)
    if path is not None:
        path.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {path}")
    return EXIT_OK
