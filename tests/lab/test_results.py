"""docs/results.md's blocks: replaced whole by the command that owns them, the rest untouched."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.errors import InputError
from lab.results import (
    begin_marker,
    cell,
    end_marker,
    figures_table,
    replace_block,
    stamp,
    write_blocks,
)
from lab.results import check as results_check

DOC = """# Results

Hand-written text.

<!-- begin bench model -->
old table
<!-- end bench model -->

More text.
"""


def test_a_block_is_replaced_whole_and_the_rest_kept() -> None:
    out = replace_block(DOC, "bench model", ["| a | b |", "new"])
    assert out == DOC.replace("old table", "| a | b |\nnew")


def test_a_new_block_goes_at_the_end_and_a_second_write_changes_nothing_else() -> None:
    once = replace_block(DOC, "faults", ["t1"])
    assert once.endswith("More text.\n\n<!-- begin faults -->\nt1\n<!-- end faults -->\n")
    twice = replace_block(once, "faults", ["t2"])
    assert twice == once.replace("t1", "t2")
    assert replace_block(twice, "bench model", ["x"]).count("<!-- begin") == 2


@given(st.text(st.characters(blacklist_characters="<>"), max_size=200),
       st.lists(st.text(st.characters(blacklist_characters="<>\n"), max_size=30), max_size=5))
def test_replacing_is_idempotent_and_keeps_what_surrounds_it(before: str, body: list[str]) -> None:
    text = replace_block(before, "soak", ["first"])
    out = replace_block(text, "soak", body)
    assert replace_block(out, "soak", body) == out
    i = out.index(begin_marker("soak"))
    assert out[:i] == text[:text.index(begin_marker("soak"))]
    inner = out[i + len(begin_marker("soak")) + 1:out.index(end_marker("soak"))]
    assert inner == "".join(line + "\n" for line in body)


@pytest.mark.parametrize("broken", [
    DOC.replace("<!-- end bench model -->\n", ""),
    DOC.replace("<!-- begin bench model -->\n", ""),
    DOC + "<!-- begin bench model -->\n",
    DOC.replace("<!-- begin bench model -->\nold table\n<!-- end bench model -->",
                "<!-- end bench model -->\nold table\n<!-- begin bench model -->"),
])
def test_broken_markers_are_refused_in_one_line(broken: str) -> None:
    with pytest.raises(InputError) as err:
        replace_block(broken, "bench model", ["x"])
    assert str(err.value).startswith("results file: block 'bench model' must be one ")
    assert "\n" not in str(err.value)


def test_cells() -> None:
    assert cell(3.14159) == "3.142" and cell(123456.7) == "123,457" and cell(12) == "12"
    assert cell(math.nan) == "nan" and cell(None) == "null" and cell(True) == "true"
    assert cell({"p50": 1.5, "p99": 2.25, "max": 9.0, "n": 1480, "mean": 1.6}) == \
        "1.5 / 2.25 / 9 (p50 / p99 / max, n 1,480)"
    assert cell("a|b") == "a\\|b"
    long = cell(list(range(200)))
    assert len(long) <= 160 and long.endswith("…")


def test_figures_table_and_stamp() -> None:
    assert figures_table({"ik_us": 2.1, "verdicts": {"50/s": "clean"},
                          "tick_us": {"p50": 1.0, "p99": 2.0, "max": 3.0},
                          "trials": [{"rate_hz": 50.0, "ok": True}, {"rate_hz": 100.0, "ok": False}]}) == [
        "| figure | value |", "|---|---|", "| `ik_us` | 2.1 |", "| `verdicts.50/s` | clean |",
        "| `tick_us` | 1 / 2 / 3 (p50 / p99 / max) |",
        "| `trials` | rate_hz 50, ok true; rate_hz 100, ok false |"]
    line = stamp("stewart-hil bench --only model", when=0.0)
    assert line.startswith("Written by `stewart-hil bench --only model` on ") and "Python 3." in line


def test_write_blocks_makes_the_file_and_refuses_an_unwritable_one(tmp_path: Path) -> None:
    p = write_blocks(tmp_path / "results.md", {"faults": ["t"]})
    assert p.read_text() == "# Results\n\n<!-- begin faults -->\nt\n<!-- end faults -->\n"
    with pytest.raises(InputError, match="cannot"):
        write_blocks(tmp_path / "no" / "such" / "results.md", {"faults": ["t"]})


def test_check_before_a_long_run(tmp_path: Path) -> None:
    good = tmp_path / "r.md"
    good.write_text(DOC)
    results_check(good)
    results_check(tmp_path / "new.md")  # made when written
    bad = tmp_path / "bad.md"
    bad.write_text(DOC.replace("<!-- end bench model -->\n", ""))
    with pytest.raises(InputError, match="block 'bench model'"):
        results_check(bad)
    with pytest.raises(InputError, match="no such folder"):
        results_check(tmp_path / "missing" / "r.md")


def test_bench_writes_its_section_table(tmp_path: Path) -> None:
    from hil.cli import main

    doc = tmp_path / "results.md"
    other = DOC.replace("bench model", "bench planner")
    doc.write_text(other)
    assert main(["bench", "--only", "model", "--results", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith(other.rstrip("\n"))  # the hand-written text and the other block kept
    block = text[text.index("<!-- begin bench model -->"):]
    assert block.splitlines()[1].startswith("Written by `stewart-hil bench --only model` on ")
    assert "| `" in block and block.rstrip().endswith("<!-- end bench model -->")


def test_bench_tables_from_an_earlier_json(tmp_path: Path) -> None:
    from hil.cli import main

    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"host": {"time": "2026-12-25T15:18:00", "description": "the lab PC"},
                                 "model": {"ik_single_us": 2.3}, "can": {"skipped": "no"}}))
    doc = tmp_path / "results.md"
    assert main(["bench", "--from-json", str(bench), "--results", str(doc)]) == 0
    assert doc.read_text() == ("# Results\n\n<!-- begin bench model -->\n"
                               "Written by `stewart-hil bench --only model` on the lab PC, "
                               "2026-12-25 15:18.\n\n"
                               "| figure | value |\n|---|---|\n| `ik_single_us` | 2.3 |\n"
                               "<!-- end bench model -->\n")
    assert main(["bench", "--from-json", str(bench)]) == 2
