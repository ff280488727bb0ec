"""Running ``hil.cli.main`` in-process for the fuzz tests: a fresh scratch directory as
the working directory, captured output, and the documented-errors-only check."""

from __future__ import annotations

import contextlib
import io
import socket
import tempfile
import uuid
from pathlib import Path

from hil.cli import main
from hil.errors import EXIT_UNREACHABLE, EXIT_USAGE


def scratch(tmp: Path, owned_port: int) -> dict[str, str]:
    """The files the words refer to, made fresh for each example."""
    (tmp / "good.toml").write_text("[scheduler]\nrate_hz = 50.0\n")
    (tmp / "bad.toml").write_text("[geometry]\nbase_radius_m = nan\n")
    (tmp / "junk.bin").write_bytes(b"\xff\x00[[[\n=\x80")
    (tmp / "seq.toml").write_text("[[segment]]\npose = [0.0, 0.0, 0.004, 0.0, 0.0, 0.0]\n"
                                  "fastest = true\n")
    (tmp / "badseq.toml").write_text("[[segment]]\npose = [0.0, 0.0, 9.0, 0.0, 0.0, 0.0]\n"
                                     "duration_s = -1\n")
    (tmp / "poses.csv").write_text("x,y,z,roll,pitch,yaw\n0,0,0.1,0,0,0\n0.01,0,0.1,0,0.05,0\n")
    (tmp / "key.bin").write_bytes(bytes(range(32)))
    (tmp / "key.hex").write_text(bytes(range(32)).hex() + "\n")
    (tmp / "bad.key").write_bytes(b"12345")
    (tmp / "blocker").write_text("a file where a directory would have to be")
    (tmp / "empty").mkdir()
    (tmp / "notele").mkdir()
    (tmp / "notele" / "telemetry.csv").write_text("a,b\n1,2\n")
    return {"tmp": str(tmp), "good": str(tmp / "good.toml"), "bad": str(tmp / "bad.toml"),
            "junk": str(tmp / "junk.bin"), "seq": str(tmp / "seq.toml"),
            "badseq": str(tmp / "badseq.toml"), "poses": str(tmp / "poses.csv"),
            "key": str(tmp / "key.bin"), "hexkey": str(tmp / "key.hex"),
            "badkey": str(tmp / "bad.key"), "owned": str(owned_port),
            "channel": f"fuzz-cli-{uuid.uuid4().hex[:8]}"}


def run_cli(template: list[str], files: dict[str, bytes] | None = None
            ) -> tuple[int, str, str, list[str]]:
    """``main(argv)`` in a fresh scratch directory (also the working directory), with a
    UDP port on 127.0.0.1 held open so that a follow or feed-sim on it is refused.
    ``{name}`` in a word is a scratch path (see :func:`scratch`); ``files`` are written
    into the scratch directory first (relative names, parents made)."""
    with tempfile.TemporaryDirectory(prefix="fuzz-cli-") as tmp, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        paths = scratch(Path(tmp), held.getsockname()[1])
        for name, blob in (files or {}).items():
            (Path(tmp) / name).parent.mkdir(parents=True, exist_ok=True)
            (Path(tmp) / name).write_bytes(blob)
        argv = [w.format(**paths) for w in template]
        out, err = io.StringIO(), io.StringIO()
        with contextlib.chdir(tmp), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    return code, out.getvalue(), err.getvalue(), argv


def check_documented(code: int, out: str, err: str, argv: list[str]) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    where = f"argv {argv}: exit {code}, stderr {err!r}"
    assert isinstance(code, int) and 0 <= code <= 5, where
    assert "Traceback" not in err and "Traceback" not in out, where
    assert "internal error" not in out and "internal error" not in err, where
    if code == EXIT_USAGE:
        assert len(lines) == 1 and lines[0].startswith("stewart-hil"), where
    if code == EXIT_UNREACHABLE:  # a refusal says so in one line; ik lists violations on stdout
        assert len(lines) <= 1, where
