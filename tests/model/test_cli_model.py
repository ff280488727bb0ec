import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_OK, EXIT_UNREACHABLE, EXIT_USAGE


def test_ik_prints_lengths(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ik", "--pose=0,0,0.1,0,0,0", "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out[0]["reachable"] is True
    assert out[0]["lengths_m"] == pytest.approx([0.378265635] * 6, abs=1e-9)


def test_ik_unreachable_exit_3(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ik", "--pose", "0,0,0.1,15,20,30", "--degrees"]) == EXIT_UNREACHABLE
    assert "leg 3 stroke_max" in capsys.readouterr().out


def test_ik_paper_euler(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ik", "--pose", "0,0,0.1,15,20,30", "--degrees", "--euler", "xyz"]) == 3
    assert "leg 6 stroke_min" in capsys.readouterr().out


def test_ik_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "p.csv"
    f.write_text("x,y,z,roll,pitch,yaw\n0,0,0.1,0,0,0\n0,0,0.05,0,0,0.1\n")
    assert main(["ik", "--poses", str(f), "--json"]) == EXIT_OK
    assert len(json.loads(capsys.readouterr().out)) == 2


@pytest.mark.parametrize(
    "argv",
    [
        ["ik", "--pose", "0,0,0.1"],
        ["ik", "--pose", "0,0,nan,0,0,0"],
        ["ik", "--pose", "a,b,c,d,e,f"],
        ["ik"],
        ["fk", "--legs", "1,2,3"],
        ["--config", "/nonexistent.toml", "ik", "--pose", "0,0,0,0,0,0"],
    ],
)
def test_bad_input_one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err


def test_fk_round_trip(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fk", "--legs", ",".join(["0.378265635"] * 6), "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["pose"][2] == pytest.approx(0.1, abs=1e-8)


def test_fk_no_solution_exit_3(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fk", "--legs", "0.3,0.3,0.3,0.3,0.3,3"]) == EXIT_UNREACHABLE
    assert "did not converge" in capsys.readouterr().err


def test_fk_of_legs_past_the_stroke_closes_but_is_unreachable(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # 1 m legs close the platform 0.73 m up: a pose, but not one the actuators reach.
    assert main(["fk", "--legs", "1,1,1,1,1,1", "--json"]) == EXIT_UNREACHABLE
    out = json.loads(capsys.readouterr().out)
    assert out["reachable"] is False
    assert {v["leg"] for v in out["violations"] if v["quantity"] == "stroke_max"} == set(range(1, 7))
    assert main(["fk", "--legs", ",".join(["0.378265635"] * 6)]) == EXIT_OK
    text = capsys.readouterr().out
    assert "-0.000000000" not in text and "outside the workspace" not in text


def test_config_goes_before_or_after_the_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    f = tmp_path / "tall.toml"
    f.write_text("[geometry]\nhome_height_m = 0.3\n")
    home = ["--pose", "0,0,0,0,0,0", "--json"]

    def legs(argv: list[str]) -> float:
        assert main(argv) == EXIT_OK
        return float(json.loads(capsys.readouterr().out)[0]["lengths_m"][0])

    default = legs(["ik", *home])
    before = legs(["--config", str(f), "ik", *home])
    after = legs(["ik", *home, "--config", str(f)])
    assert before == after and after > default + 0.03
    assert main(["ik", *home, "--config", str(tmp_path / "missing.toml")]) == EXIT_USAGE
    assert "cannot read config" in capsys.readouterr().err


def test_sizing_shows_the_corrections(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sizing"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "0.024" in out and "0.0477" in out
    assert "61.9 N" in out


def test_unknown_command_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fly"]) == EXIT_USAGE
    assert "invalid choice" in capsys.readouterr().err
