"""The soak's table, as docs/results.md shows it: one row per part, from ``soak.json``.

``stewart-hil soak`` writes ``soak.md`` beside ``soak.json``; ``stewart-hil soak --table
FILE...`` prints one table from several runs (parts run apart with ``--only``). Every cell
comes from what the part measured; nothing is filled in by hand.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from hil.errors import InputError
from lab.soak.run import soak_ok

HEADER = ("| part | chain | ticks | simulated | late p50 / p99 / max | overruns | limit violations "
          "| setpoints on the CAN wire | RSS MB, 2nd tenth → last tenths | max error | result |\n"
          "|---|---|---:|---:|---|---:|---:|---|---|---:|---|")

_WHAT = {
    "sim-can": "six drives with the twin as their plant",
    "sim-twin": "the twin alone",
    "wall-spiral": "spiral, drives + twin",
    "wall-follow": "MAVLink feed with turbulence, drives + twin",
    "wall-follow-hour": "MAVLink feed, feed-sim's circuit (take-off, climb, turns), drives + twin",
}


def _num(v: Any, fmt: str) -> str:
    return "n/a" if v is None else fmt.format(v)


def _chain(p: dict[str, Any]) -> str:
    what = _WHAT.get(str(p.get("part")), str(p.get("part")))
    where = f"; drives: {p['drives']}" if p.get("drives") else ""
    return f"{p.get('backend')}, {p.get('clock')} clock, {_num(p.get('rate_hz'), '{:g}')} Hz, {what}{where}"


def _wire(p: dict[str, Any]) -> str:
    w = p.get("wire")
    if not w:
        return "—"
    return (f"{w['matched']}/{w['ticks']} found once, lost {w['lost']}, "
            f"duplicated {w['duplicated']}, wrong {w['wrong']}")


def _rss(p: dict[str, Any]) -> str:
    text = (f"{_num(p.get('rss_start_mb'), '{:.1f}')} → {_num(p.get('rss_end_mb'), '{:.1f}')}"
            f" (peak {_num(p.get('rss_peak_mb'), '{:.1f}')})")
    if p.get("drives_rss_start_mb") is not None:
        text += (f"; drives {p['drives_rss_start_mb']:.1f} → "
                 f"{_num(p.get('drives_rss_end_mb'), '{:.1f}')}")
    return text


def _result(p: dict[str, Any]) -> str:
    ok = soak_ok([p])
    notes = []
    stops = p.get("host_stops") or []
    for i, stop in enumerate(stops):
        went_on = i + 1 < int(p.get("segments", 1))
        notes.append(f"quick stop after {stop['after_s']:.0f} s in a {stop['host_stall_ms']:.0f} ms "
                     f"host stall{', went on' if went_on else ''}")
    return "; ".join(["passed" if ok else "FAILED", *notes])


def row(p: dict[str, Any]) -> str:
    late = (f"{_num(p.get('late_p50_ms'), '{:.3f}')} / {_num(p.get('late_p99_ms'), '{:.3f}')} / "
            f"{_num(p.get('late_max_ms'), '{:.1f}')} ms")
    cells = (p.get("part"), _chain(p), _num(p.get("ticks"), "{:d}"),
             _num(p.get("duration_s"), "{:.0f} s"), late, _num(p.get("overruns"), "{:d}"),
             _num(p.get("limit_violations"), "{:d}"), _wire(p), _rss(p),
             _num(p.get("max_err_mm"), "{:.2f} mm"), _result(p))
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table(parts: Iterable[dict[str, Any]]) -> str:
    rows = [HEADER]
    for p in parts:
        try:
            rows.append(row(p))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(f"soak part {p.get('part')!r}: not as soak.json writes it "
                             f"({type(exc).__name__}: {exc})") from None
    return "\n".join(rows) + "\n"


def load_parts(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    """The parts of several ``soak.json`` files, in the order given."""
    parts: list[dict[str, Any]] = []
    for path in paths:
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
            found = data["parts"]
        except OSError as exc:
            raise InputError(f"--table {p}: cannot read: {exc.strerror}") from None
        except (ValueError, KeyError, TypeError):
            raise InputError(f"--table {p}: not a soak.json (no 'parts' list)") from None
        if not isinstance(found, list) or not all(isinstance(x, dict) and "part" in x for x in found):
            raise InputError(f"--table {p}: not a soak.json (no 'parts' list)")
        parts.extend(found)
    return parts
