from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hil.config import Config
from hil.errors import InputError, PlanningError
from hil.geometry import Platform
from trajectories.library import build
from trajectories.sequence import parse_sequence

NEUTRAL = (0.0, 0.0, 0.1)
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def parse(text: str, dof: int = 6):  # type: ignore[no-untyped-def]
    return parse_sequence(text, "seq.toml", neutral_translation=NEUTRAL, dof=dof)


def test_degrees_rotation_and_fastest() -> None:
    seq = parse(
        'name = "x"\ndegrees = true\n[[segment]]\nrotation = [0, 0, 30]\nduration_s = 4\n'
        "[[segment]]\npose = [0.01, 0, 0.12, 10, 0, 0]\nfastest = true\n"
    )
    assert seq.name == "x"
    assert seq.segments[0].pose == pytest.approx((0, 0, 0.1, 0, 0, math.radians(30)))
    assert seq.segments[0].duration_s == 4.0
    assert seq.segments[1].duration_s is None
    assert seq.segments[1].pose[3] == pytest.approx(math.radians(10))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[segment]]\npose = [0, 0, 0.1, 0, 0]\nfastest = true\n",
         "segment 1: key 'pose': must be a list of 6 numbers"),
        ("[[segment]]\nrotation = [0, 0, 0]\nfastest = true\n[[segment]]\nrotation = [0, 0, 0]\n",
         "segment 2: give exactly one of 'duration_s' or 'fastest = true'"),
        ("[[segment]]\nrotation = [0, 0, 0]\nduration_s = -1\n",
         "segment 1: key 'duration_s' = -1: must be a number of seconds in (0, 7200]"),
        # Ruckig cannot plan a move much past 7600 s (result -101): refused at the file.
        ("[[segment]]\nrotation = [0, 0, 0.1]\nduration_s = 8000\n",
         "segment 1: key 'duration_s' = 8000: must be a number of seconds in (0, 7200]"),
        ("[[segment]]\nrotation = [0, 0, 0]\nduration_s = nan\n",
         "segment 1: key 'duration_s' = nan"),
        ("[[segment]]\nrotation = [0, inf, 0]\nfastest = true\n",
         "segment 1: key 'rotation': value 2 = inf must be finite"),
        ("[[segment]]\nrotation = [0, 0, 0]\nfastest = true\nspeed = 3\n",
         "segment 1: unknown key 'speed'"),
        ("[[segment]]\nfastest = true\n", "segment 1: give exactly one of 'pose'"),
        ("degrees = 1\n[[segment]]\nrotation = [0, 0, 0]\nfastest = true\n", "key 'degrees'"),
        ("title = 'x'\n", "unknown key 'title'"),
        ("name = 'x'\n", "needs at least one [[segment]]"),
        ("[[segment]]\nrotation = [0, 0, 0\nfastest = true\n", "not valid TOML"),
        ("[[segment]]\nrotation = [0, 'a', 0]\nfastest = true\n", "value 2 = 'a' is not a number"),
    ],
)
def test_malformed_sequences_name_the_segment_and_key(text: str, message: str) -> None:
    with pytest.raises(InputError, match=r"seq\.toml") as info:
        parse(text)
    assert message in str(info.value)


def test_toml_syntax_error_gives_the_line() -> None:
    with pytest.raises(InputError, match=r"line 3"):
        parse("[[segment]]\nrotation = [0, 0, 0]\nfastest = = true\n")


def test_three_dof_refuses_a_translation() -> None:
    text = "[[segment]]\npose = [0, 0, 0.15, 0, 0, 0.1]\nfastest = true\n"
    assert parse(text, dof=6).segments[0].pose[2] == 0.15
    with pytest.raises(InputError, match=r"segment 1: key 'pose' translates .* --dof 3"):
        parse(text, dof=3)
    ok = "[[segment]]\npose = [0, 0, 0.1, 0, 0, 0.1]\nfastest = true\n"
    assert parse(ok, dof=3).segments[0].pose[5] == 0.1


def test_examples_plan_and_pass(config: Config, platform: Platform) -> None:
    from trajectories.preflight import require_ok

    for path, dof in ((EXAMPLES / "demo-sequence.toml", 6), (EXAMPLES / "rpr-3dof.toml", 3)):
        traj = build(str(path), config, platform, dof=dof)
        require_ok(traj, platform, 50.0, max_leg_speed_m_s=config.actuator.max_speed_m_s)


def test_duration_too_short_in_a_file_says_the_shortest(
    tmp_path: Path, config: Config, platform: Platform
) -> None:
    f = tmp_path / "short.toml"
    f.write_text("degrees = true\n[[segment]]\nrotation = [0, 20, 0]\nduration_s = 0.3\n")
    with pytest.raises(PlanningError, match=r"segment 1 .*0.3 s is shorter .*shortest possible"):
        build(str(f), config, platform)


def test_missing_file(config: Config, platform: Platform) -> None:
    with pytest.raises(InputError, match="cannot read sequence"):
        build("nope/missing.toml", config, platform)


def test_a_file_that_is_not_utf8_is_refused(tmp_path: Path, config: Config,
                                            platform: Platform) -> None:
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'[[segment]]\nlabel = "yaw 30\xb0"\nrotation = [0, 0, 0.5]\nfastest = true\n')
    with pytest.raises(InputError, match="not a text file"):
        build(str(f), config, platform)


def test_sequence_starts_and_ends_at_rest(tmp_path: Path, config: Config, platform: Platform) -> None:
    f = tmp_path / "s.toml"
    f.write_text("[[segment]]\npose = [0.01, 0.0, 0.11, 0.0, 0.05, 0.0]\nfastest = true\n")
    traj = build(str(f), config, platform)
    np.testing.assert_allclose(traj.start_state[0], platform.neutral_pose)
    np.testing.assert_allclose(traj.end_state[1], 0.0, atol=1e-9)
