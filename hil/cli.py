"""The ``stewart-hil`` command line.

Each subcommand lives in a module with ``add_arguments(parser)`` and ``run(args) ->
int``: ``hil/commands/<name>.py``, or for the lab's commands (bench, soak, faults)
a module of ``lab``, named here by its path so that the product imports no lab
code; they are imported only when chosen, so ``stewart-hil ik``
never imports pybullet or python-can. Errors from :mod:`hil.errors` become one
line on stderr and their exit code; this is the only place that exits.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from hil.errors import EXIT_USAGE, StewartError

# name -> (module, one-line help); a bare module name is hil.commands.<module>.
COMMANDS: dict[str, tuple[str, str]] = {
    "ik": ("ik", "inverse kinematics: six leg lengths per pose"),
    "fk": ("fk", "forward kinematics: the pose for six leg lengths"),
    "sizing": ("sizing", "the paper's actuator sizing beside the Jacobian statics"),
    "bench": ("lab.bench.command", "benchmarks: print a table and write JSON"),
    "soak": ("lab.soak.command", "long runs of the whole chain: limits, setpoints on the wire, memory"),
    "faults": ("lab.faults.command",
               "inject each fault mid-run; check the reaction, time to safe state, limits"),
    "run": ("run", "run a trajectory through the whole chain on a backend"),
    "plot": ("plot", "PNG plots of a run directory"),
    "demo": ("demo", "the main job: the paper's tests and the spiral through the full chain"),
    "check": ("check", "pre-flight a trajectory: workspace margins or the first violation"),
    "follow": ("follow", "follow a vehicle's motion from MAVLink (washout, jerk-limited)"),
    "feed-sim": ("feedsim", "publish a scripted flight over MAVLink as a vehicle would"),
    "servos": ("servos", "virtual CiA 402 servo drives (the firmware core) on a CAN bus"),
    "can": ("can", "find CiA 402 drives on a bus (scan) and see what bring-up would do (probe)"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # One line, the documented usage exit code.
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="stewart-hil", description=__doc__.splitlines()[0])
    parser.add_argument("--config", metavar="FILE", help="TOML config (default: the shipped one)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text, add_help=False)
            continue
        mod = importlib.import_module(module if "." in module else f"hil.commands.{module}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Also after the command (`run test2 --config f.toml`); SUPPRESS keeps a
        # --config given before the command when this one is absent.
        p.add_argument("--config", metavar="FILE", default=argparse.SUPPRESS,
                       help="TOML config (default: the shipped one)")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _chosen(argv: Sequence[str]) -> str | None:
    it = iter(argv)
    for a in it:
        if a == "--config":
            next(it, None)
        elif a.startswith("--config="):
            continue
        elif a in COMMANDS:
            return a
        elif not a.startswith("-"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(_chosen(args_in))
        args = parser.parse_args(args_in)
    except SystemExit as exc:  # argparse's own exit: usage errors and --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    try:
        code: int = args._run(args)
    except StewartError as exc:
        print(f"stewart-hil {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"stewart-hil {args.command}: interrupted", file=sys.stderr)
        return 130
    return code


def entry() -> None:
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (`stewart-hil sizing | head`): not an error of ours.
        # Point stdout at /dev/null so the interpreter's own flush at exit is quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        code = 0
    sys.exit(code)


if __name__ == "__main__":
    entry()
