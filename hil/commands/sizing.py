"""``stewart-hil sizing``: the paper's actuator calculation, corrected, beside the Jacobian."""

from __future__ import annotations

import argparse
import dataclasses
import json

from hil.commands.inputs import config_and_platform
from hil.errors import EXIT_OK
from hil.sizing import sizing_rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    config, platform = config_and_platform(args)
    rows = sizing_rows(config, platform)
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=2, ensure_ascii=False))
        return EXIT_OK
    heads = ("quantity", "paper", "here", "note")
    widths = [max(len(h), *(len(getattr(r, h)) for r in rows)) for h in heads]
    print("  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        cells = (r.quantity, r.paper, r.here, r.note)
        print("  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)))
    return EXIT_OK
