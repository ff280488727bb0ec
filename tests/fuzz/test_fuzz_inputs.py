"""Fuzzing every file and argument path of the Python side: documented errors only, nothing past the guard."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.cli import main
from hil.config import Config, config_from_mapping, load_config
from hil.errors import StewartError
from hil.geometry import Platform
from hil.guard import Guard, GuardViolation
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


argv_words = st.sampled_from([
    "ik", "fk", "check", "run", "plot", "sizing", "--pose", "--legs", "--degrees", "--euler",
    "xyz", "zyx", "--json", "--rate", "0", "-1", "50", "1e9", "nan", "--clock", "sim", "wall",
    "test1", "test2", "spiral", "nope", "0,0,0.1,0,0,0", "0,0,nan,0,0,0", "1,2,3", "--dof", "3",
    "--config", "/nonexistent", "--backend", "mirror", "bogus", "--poses", "--out",
])


@given(st.lists(argv_words, max_size=6))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_cli_arguments_never_raise(tmp_path: Path, argv: list[str]) -> None:
    # Runs are forced onto the stepped clock and a scratch directory: nothing real moves.
    if "run" in argv:
        argv = [*argv, "--clock", "sim", "--out", str(tmp_path / "r"), "--quiet"]
    code = main(argv)
    assert isinstance(code, int) and 0 <= code <= 5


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
