"""The CAN bench with the drives in a process of their own: ``stewart-hil servos`` (its
command code, :func:`hil.commands.servos.serve`, with the bench's configuration) over
udp_multicast in a private network namespace (:mod:`hil.testing.netns`), and the
master in a child of the bench beside it, as the soak's wall-clock parts and the
transport tests run them. On request, cProfile of both.

    python -m lab.bench.canmaster_external master --config PICKLE --rate HZ --seconds S \\
        --peers DIR --out JSON [--profile JSON] [--baseline]
    python -m lab.bench.canmaster_external drives --config PICKLE [--profile JSON] \\
        [--baseline] -- SERVOS ARGS...

The profiles cover the measured ticks for the master (its cycle thread, which receives
too during the run), and the drives' thread from its start (bring-up's few hundred
frames beside 10 s of cycles).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import json
import pickle
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from hil.backends.base import BackendOptions
from hil.canmaster import echo
from hil.canmaster.backend import CanBackend
from hil.cli import build_parser
from hil.commands import servos
from hil.config import Config
from hil.errors import StewartError
from hil.geometry import Platform
from hil.testing import netns
from lab.bench.canmaster_baseline import baseline_drives, baseline_master
from lab.bench.canmaster_measure import CLEAN_SECONDS, measure

_TOP = 12  # functions per thread in a profile's summary
_FILE_WAIT_S = 20.0  # for the drives' files, written once the master's exit has stopped them


def problem() -> str | None:
    """Why the external drives cannot be run here (no private network namespace), or None."""
    return netns.problem()


def _nodes_arg(config: Config) -> str:
    return ",".join(str(n) for n in config.can.node_ids)


def external_run(config: Config, rate: float, seconds: float | None = None, *,
                 profile: bool = False, baseline: bool = False, drives_nice: int = 0) -> dict[str, Any]:
    """One run at ``rate``: master here in a child, drives in theirs, in a fresh namespace.

    ``baseline``: as before the changes of
    :data:`lab.bench.canmaster_baseline.BASELINE`, for a comparison in the same
    run. ``drives_nice``: the drives' process's nice value (the bench leaves both at 0; a
    test beside busy loops raises the drives, as real drives are never held by the PC)."""
    seconds = CLEAN_SECONDS if seconds is None else seconds
    with tempfile.TemporaryDirectory(prefix="can-bench-") as tmp:
        d = Path(tmp)
        cfg = d / "config.pickle"
        cfg.write_bytes(pickle.dumps(config))
        out, report = d / "master.json", d / "drives.json"
        master_prof, drives_prof = d / "master-profile.json", d / "drives-profile.json"
        py = [sys.executable, "-m", "lab.bench.canmaster_external"]
        old = ["--baseline"] if baseline else []
        drives = [*(["nice", "-n", str(drives_nice)] if drives_nice else []),
                  *py, "drives", "--config", str(cfg), *old,
                  *(["--profile", str(drives_prof)] if profile else []),
                  "--", "--interface", "udp_multicast", "--channel", netns.GROUP,
                  "--nodes", _nodes_arg(config), "--report", str(report)]
        master = [*py, "master", "--config", str(cfg), "--rate", repr(rate), "--seconds", repr(seconds),
                  "--peers", str(d / "peers"), "--out", str(out), *old,
                  *(["--profile", str(master_prof)] if profile else [])]
        argv = netns.command(master, d / "peers", ready_peers=[drives])
        try:
            r = subprocess.run(argv, capture_output=True, text=True, timeout=seconds + 180)
        except subprocess.TimeoutExpired:
            return {"rate_hz": rate, "ticks": 0, "overruns": 0, "clean": False,
                    "fault": f"the master did not end within {seconds + 180:g} s"}
        if not out.exists():
            tail = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
            return {"rate_hz": rate, "ticks": 0, "overruns": 0, "clean": False,
                    "fault": f"master: {tail}"}
        res: dict[str, Any] = json.loads(out.read_text())
        rep = _wait_json(report)
        if rep is not None:
            res["drives_report"] = {k: rep.get(k) for k in ("tick_late_max_ms", "caught_up", "frames_in",
                                                            "send_errors", "deliver_max_ms")}
        if profile:
            ticks = max(1, int(res.get("ticks") or 0))
            res = {"rate_hz": rate, "ticks": res.get("ticks"), "fault": res.get("fault"),
                   "overruns": res.get("overruns"), "note": "under cProfile: times inflated; "
                   "compare the parts with each other, not with the runs"}
            res["master"] = _per_tick(_wait_json(master_prof, 1.0), ticks)
            res["drives"] = _per_tick(_wait_json(drives_prof), ticks)
        return res


def _wait_json(path: Path, wait_s: float = _FILE_WAIT_S) -> Any:
    end = time.monotonic() + wait_s
    while True:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            if time.monotonic() > end:
                return None
            time.sleep(0.1)


def _per_tick(prof: dict[str, list[list[Any]]] | None, ticks: int) -> dict[str, list[dict[str, Any]]] | None:
    """Each thread's top functions by own time, in calls and µs per master tick."""
    if prof is None:
        return None
    return {thread: [{"function": f, "calls_per_tick": round(n / ticks, 2),
                      "own_us_per_tick": round(1e6 * tt / ticks, 1),
                      "cumulative_us_per_tick": round(1e6 * ct / ticks, 1)} for f, n, tt, ct in rows]
            for thread, rows in prof.items()}


class ThreadProfiles:
    """``threading.setprofile`` hook: each thread started while it is set runs under a
    cProfile of its own (cProfile only ever sees the thread that enabled it)."""

    def __init__(self) -> None:
        self.profiles: list[tuple[str, cProfile.Profile]] = []

    def __call__(self, *args: Any) -> None:
        p = cProfile.Profile()
        self.profiles.append((threading.current_thread().name, p))
        p.enable()  # replaces this hook in this thread


def top(profiles: list[tuple[str, cProfile.Profile]]) -> dict[str, list[list[Any]]]:
    """Per thread: [function, calls, own s, cumulative s] of the top functions by own time."""
    out: dict[str, list[list[Any]]] = {}
    for name, p in profiles:
        st = pstats.Stats(p)
        rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:_TOP]  # type: ignore[attr-defined]
        key = name
        while key in out:
            key += "'"
        out[key] = [[f"{f[0]}:{f[1]}({f[2]})", int(v[1]), float(v[2]), float(v[3])] for f, v in rows]
    return out


def _proc_cpu_s(pid: int) -> float:
    """CPU time of every thread of process ``pid`` so far (schedstat: ns)."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue  # the thread ended meanwhile
    return total / 1e9


def _peer_pid(peers: Path) -> int | None:
    try:
        return int(next(peers.glob("peer-*.pid")).read_text())
    except (StopIteration, OSError, ValueError):
        return None


def master_main(args: argparse.Namespace) -> int:
    config: Config = pickle.loads(Path(args.config).read_bytes())
    platform = Platform.from_config(config)
    pid = _peer_pid(Path(args.peers))
    b = CanBackend(config, platform, BackendOptions({
        "interface": "udp_multicast", "channel": netns.GROUP, "drives": "external", "clock": "wall",
        "rate_hz": args.rate, "beyond_bus_budget": True}))
    res: dict[str, Any]
    try:
        b.connect()
        b.enable()
        if args.baseline:
            baseline_master(b)
        main_prof = None
        if args.profile:
            # The run's cycle receives in its own thread (canopen's notifier is stopped from
            # the end of enable): its profile is the master's receiving and sending both.
            main_prof = cProfile.Profile()
            main_prof.enable()
        res = measure(b, args.rate, args.seconds,
                      other_cpu=(lambda: _proc_cpu_s(pid)) if pid is not None else None)
        if main_prof is not None:
            main_prof.disable()
            Path(args.profile).write_text(json.dumps(top([("cycle", main_prof)])))
    except StewartError as exc:
        res = {"rate_hz": args.rate, "ticks": 0, "overruns": 0, "fault": f"bring-up: {exc}",
               "clean": False}
    finally:
        with contextlib.suppress(StewartError):  # the figures are taken; the drives stop on their own
            b.disable()
        b.close()
    # Everything the drives can have heard from the master, bring-up to NMT stop.
    res["master_frames_sent_total"] = b.summary().get("frames_sent")
    Path(args.out).write_text(json.dumps(res))
    return 0


def drives_main(args: argparse.Namespace, servos_argv: list[str]) -> int:
    config: Config = pickle.loads(Path(args.config).read_bytes())
    ns = build_parser("servos").parse_args(["servos", *servos_argv])
    hook = ThreadProfiles() if args.profile else None
    if hook is not None:
        threading.setprofile(hook)  # the drives' thread starts inside serve()
    with baseline_drives() if args.baseline else contextlib.nullcontext():
        if args.baseline:
            echo.ECHOING_INTERFACES = frozenset()  # the drives hear their own frames again
        code = servos.serve(ns, config, Platform.from_config(config))
    if hook is not None:
        Path(args.profile).write_text(json.dumps(top(hook.profiles)))
    return code


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    rest: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, rest = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(prog="python -m lab.bench.canmaster_external")
    sub = p.add_subparsers(dest="role", required=True)
    m = sub.add_parser("master")
    m.add_argument("--config", required=True)
    m.add_argument("--rate", type=float, required=True)
    m.add_argument("--seconds", type=float, required=True)
    m.add_argument("--peers", required=True)
    m.add_argument("--out", required=True)
    m.add_argument("--profile")
    m.add_argument("--baseline", action="store_true")
    dr = sub.add_parser("drives")
    dr.add_argument("--config", required=True)
    dr.add_argument("--profile")
    dr.add_argument("--baseline", action="store_true")
    args = p.parse_args(argv)
    if args.role == "master":
        return master_main(args)
    return drives_main(args, rest)


if __name__ == "__main__":
    sys.exit(main())
