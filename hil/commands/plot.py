"""``stewart-hil plot DIR``: PNG plots of a run's telemetry."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.errors import EXIT_OK
from hil.plots import plot_run


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="a run's --out directory (telemetry.csv, summary.json)")


def run(args: argparse.Namespace) -> int:
    skipped: list[str] = []
    for path in plot_run(Path(args.dir), skipped):
        print(f"wrote {path}")
    for line in skipped:
        print(f"skipped {line}")
    return EXIT_OK
