"""``stewart-hil bench``: run benchmark sections, print a table, write JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import platform as host
import time
from pathlib import Path
from typing import Any

from hil.commands.inputs import config_and_platform, output_file
from hil.errors import EXIT_OK, InputError
from lab import results as results_file
from lab.bench import SECTIONS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="FILE", help="write all figures as JSON")
    p.add_argument("--only", metavar="A,B", help=f"sections to run (of {', '.join(SECTIONS)})")
    p.add_argument("--from-json", metavar="BENCH_JSON",
                   help="run nothing: write the --results tables from an earlier --json file")
    p.add_argument("--results", metavar="FILE.md",
                   help="rewrite each section's table in this Markdown file (docs/results.md: "
                        "the block 'bench SECTION', with this machine and the date)")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.3f}" if abs(v) < 1e5 else f"{v:,.0f}"
    return str(v)


def _block(name: str, figures: dict[str, Any], when: float | None = None,
           on: str | None = None) -> dict[str, list[str]]:
    return {f"bench {name}": [results_file.stamp(f"stewart-hil bench --only {name}", when, on), "",
                              *results_file.figures_table(figures)]}


def _from_json(path: str, results: str) -> int:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        host_info = data["host"]
        when = time.mktime(time.strptime(host_info["time"], "%Y-%m-%dT%H:%M:%S"))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--from-json {path}: not a bench JSON file ({exc})") from None
    blocks: dict[str, list[str]] = {}
    for name, figures in data.items():
        if name in SECTIONS and isinstance(figures, dict) and "skipped" not in figures:
            blocks.update(_block(name, figures, when, host_info.get("description")))
    done = results_file.write_blocks(results, blocks)
    print(f"bench: {len(blocks)} tables from {path} written to {done}")
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    if args.from_json:
        if not args.results:
            raise InputError("--from-json: says where to write with --results FILE.md")
        results_file.check(args.results)
        return _from_json(args.from_json, args.results)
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
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "description": results_file.machine()},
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
            done = results_file.write_blocks(args.results, _block(name, figures))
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
