"""Fuzzing the file inputs of the Python side (configs, sequences, pose CSVs, run
directories, signing keys) and the guard: documented errors only, nothing past the guard.
Command-line arguments: tests/fuzz/test_fuzz_cli.py."""

from __future__ import annotations

import contextlib
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.config import Config, config_from_mapping, load_config
from hil.errors import EXIT_USAGE, InputError, StewartError
from hil.geometry import Platform
from hil.guard import Guard, GuardViolation
from hil.mavlink.signing import load_signing_key
from tests.fuzz.clirun import check_documented, run_cli
from trajectories import library

SECTIONS = {
    name: [f.name for f in __import__("dataclasses").fields(getattr(Config(), name))]
    for name in ("geometry", "actuator", "payload", "pwm", "scheduler", "planner", "can", "sim",
                 "mavlink", "cueing")
}

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10**6, 10**6),
    st.booleans(),
    st.text(max_size=8),
)
values = st.one_of(scalars, st.lists(scalars, max_size=7))


@st.composite
def config_mappings(draw: st.DrawFn) -> dict[str, object]:
    out: dict[str, object] = {}
    for section in draw(st.lists(st.sampled_from([*SECTIONS, "bogus"]), max_size=3, unique=True)):
        keys = [*SECTIONS.get(section, ["x"]), "typo_key"]
        table = {k: draw(values) for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))}
        out[section] = table
    return out


@given(config_mappings())
@settings(max_examples=400)
def test_config_mappings_give_a_config_or_a_config_error(data: dict[str, object]) -> None:
    try:
        cfg = config_from_mapping(data)
    except StewartError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg
        return
    Platform.from_config(cfg)  # whatever validated also builds a platform


@given(st.binary(max_size=300))
@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_config_files_of_random_bytes(tmp_path: Path, blob: bytes) -> None:
    p = tmp_path / "c.toml"
    p.write_bytes(blob)
    with contextlib.suppress(StewartError):
        load_config(p)


segment_keys = st.sampled_from(["pose", "rotation", "translation", "duration_s", "fastest", "label",
                                "nonsense"])


@st.composite
def sequence_texts(draw: st.DrawFn) -> str:
    lines = []
    if draw(st.booleans()):
        lines.append(f"degrees = {draw(st.sampled_from(['true', 'false', '3']))}")
    for _ in range(draw(st.integers(0, 3))):
        lines.append("[[segment]]")
        for key in draw(st.lists(segment_keys, max_size=3, unique=True)):
            v = draw(st.one_of(
                st.lists(st.floats(-100, 100), min_size=0, max_size=7).map(str),
                st.floats(-5, 20).map(lambda x: f"{x!r}".replace("inf", "1e999")),
                st.sampled_from(["true", "false", '"x"', "nan", "inf"]),
            ))
            lines.append(f"{key} = {v}")
    return "\n".join(lines) + "\n"


@given(sequence_texts())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_sequence_files_plan_or_refuse(tmp_path: Path, text: str) -> None:
    config = load_config()
    platform = Platform.from_config(config)
    p = tmp_path / "seq.toml"
    p.write_text(text)
    try:
        traj = library.build(str(p), config, platform)
    except StewartError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    pose, _, _ = traj.sample(traj.duration_s)
    assert np.isfinite(pose).all()


@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=6, max_size=6),
    st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6),
)
@settings(max_examples=400)
def test_guard_never_passes_a_bad_setpoint(stroke: list[float], pose: list[float]) -> None:
    platform = Platform.from_config(load_config())
    g = Guard(platform)
    pose[2] = pose[2] * 0.3 + 0.1
    try:
        g.check(0.0, pose, stroke)
    except GuardViolation:
        return
    assert all(math.isfinite(s) and -1e-9 <= s <= platform.stroke_m + 1e-9 for s in stroke)


@pytest.mark.parametrize("bad", ["", "[geometry]\nbase_radius_m = nan\n", "x = 1\n"])
def test_known_bad_configs(tmp_path: Path, bad: str) -> None:
    p = tmp_path / "c.toml"
    p.write_text(bad)
    if bad == "":
        assert load_config(p) == Config()
        return
    with pytest.raises(StewartError):
        load_config(p)


# --- files the commands read, through the command line ----------------------------------

cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
                  st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "x", "#", '"', "0x10",
                                   "1_0", "\ufeff0", "١"]),
                  st.text(max_size=6))


@st.composite
def csv_texts(draw: st.DrawFn, header: list[str] | None = None) -> bytes:
    """CSV as a user might hand it over: a header or not, ragged rows, odd cells, CRLF, a BOM,
    a NUL; or plain bytes."""
    if draw(st.integers(0, 5)) == 0:
        return draw(st.binary(max_size=200))
    rows = []
    if header is not None or draw(st.booleans()):
        names = header or ["x", "y", "z", "roll", "pitch", "yaw"]
        rows.append(draw(st.lists(st.sampled_from(names), max_size=len(names) + 2)))
    width = len(rows[0]) if rows and rows[0] else 6
    for _ in range(draw(st.integers(0, 4))):
        rows.append(draw(st.lists(cells, min_size=max(0, width - 2), max_size=width + 2)))
    text = draw(st.sampled_from(["\n", "\r\n"])).join(",".join(r) for r in rows)
    if draw(st.integers(0, 6)) == 0:
        text = "\ufeff" + text
    blob = text.encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 6)) == 0:
        at = draw(st.integers(0, len(blob)))
        blob = blob[:at] + b"\x00" + blob[at:]
    return blob


@given(csv_texts())
@settings(max_examples=120, deadline=None)
def test_pose_csv_files_give_lengths_or_one_line(blob: bytes) -> None:
    check_documented(*run_cli(["ik", "--poses", "p.csv"], {"p.csv": blob}))


TELEMETRY = ["t_s", "late_ms", "phase", "skipped", "cmd_x_m", "cmd_z_m", "meas_x_m",
             "cmd_leg1_m", "meas_leg1_m", "pwm1_us"]
summaries = st.one_of(
    st.none(), st.binary(max_size=40),
    st.sampled_from([b"{}", b"[]", b"null", b"3", b'"x"', b'{"trajectory": 3, "backend": null}',
                     b'{"trajectory": "t"', b"\xff\xfe"]),
)


# Found by this fuzz, and fixed (the minimal cases are kept below): plot read telemetry.csv
# and summary.json unguarded (not UTF-8, a short row, summary not JSON / not an object / a
# directory), and a CSV field over csv's 131072-character limit raised in plot and ik --poses.


@given(csv_texts(TELEMETRY), summaries)
@settings(max_examples=40, deadline=None, report_multiple_bugs=False)
def test_run_directories_plot_or_give_one_line(telemetry: bytes, summary: bytes | None) -> None:
    files = {"run/telemetry.csv": telemetry}
    if summary is not None:
        files["run/summary.json"] = summary
    check_documented(*run_cli(["plot", "run"], files))


GOOD_TELEMETRY = b"t_s,late_ms\n0,1\n0.02,2\n"
HUGE_FIELD = b"0," + b"1" * 200_000 + b"\n"


@pytest.mark.parametrize("argv,files", [
    pytest.param(["plot", "run"], {"run/telemetry.csv": b"\x80"}, id="plot-not-utf8"),
    pytest.param(["plot", "run"], {"run/telemetry.csv": b"t_s,phase\n0.0"}, id="plot-short-row"),
    pytest.param(["plot", "run"], {"run/telemetry.csv": GOOD_TELEMETRY,
                                   "run/summary.json": b'{"trajectory": "t"'},
                 id="plot-summary-not-json"),
    pytest.param(["plot", "run"], {"run/telemetry.csv": GOOD_TELEMETRY, "run/summary.json": b"[]"},
                 id="plot-summary-a-list"),
    pytest.param(["plot", "run"], {"run/telemetry.csv": GOOD_TELEMETRY, "run/summary.json/x": b""},
                 id="plot-summary-a-directory"),
    pytest.param(["plot", "run"], {"run/telemetry.csv": b"t_s,late_ms\n" + HUGE_FIELD},
                 id="plot-huge-field"),
    pytest.param(["ik", "--poses", "p.csv"], {"p.csv": HUGE_FIELD}, id="ik-huge-field"),
])
def test_bad_files_are_refused_in_one_line(argv: list[str], files: dict[str, bytes]) -> None:
    code, out, err, real = run_cli(argv, files)
    check_documented(code, out, err, real)
    assert code == EXIT_USAGE


@given(st.one_of(st.binary(max_size=80), st.binary(min_size=32, max_size=32),
                 st.text("0123456789abcdefABCDEF \n\t", min_size=60, max_size=70).map(str.encode)))
@settings(max_examples=150)
def test_signing_key_files_give_a_key_or_one_line(blob: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "k"
        path.write_bytes(blob)
        try:
            key = load_signing_key(path)
        except InputError as exc:
            assert str(exc) and "\n" not in str(exc)
            return
    assert len(key) == 32
