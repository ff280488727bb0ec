"""docs/results.md's measured tables, written by the commands that measure them.

Each table lives in a block of the Markdown file between two comment lines,

    <!-- begin bench model -->
    ...
    <!-- end bench model -->

which ``bench --results``, ``faults --results`` and ``soak --results`` (the Makefile's
``make bench|faults|soak``) rewrite, with the command and the machine it ran on. Text
outside the blocks is left as it is; a block not yet in the file is added at its end.
A block is only ever replaced whole, by the command that owns it.
"""

from __future__ import annotations

import json
import math
import os
import platform as host
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.errors import InputError

_STATS = ("p50", "p99", "max")  # a distribution: p50 and p99, max where kept
_WIDE = 160  # characters of a value in a table cell; the rest is in the command's JSON


def begin_marker(name: str) -> str:
    return f"<!-- begin {name} -->"


def end_marker(name: str) -> str:
    return f"<!-- end {name} -->"


def machine() -> str:
    """This host in one line: CPUs, memory, kernel, Python."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem = f", {int(line.split()[1]) / 2**20:.0f} GiB"
                break
    except (OSError, ValueError, IndexError):
        pass
    cpus = os.cpu_count() or 0
    return (f"{cpus} CPU{'s' if cpus != 1 else ''}" + (f" ({model})" if model else "") + mem
            + f", {host.system()} {host.release()}, Python {host.python_version()}")


def stamp(command: str, when: float | None = None, on: str | None = None) -> str:
    """The line above a written table: what measured it, where (``on``: this host) and when."""
    t = time.strftime("%Y-%m-%d %H:%M", time.localtime(when))
    return f"Written by `{command}` on {on or machine()}, {t}."


def _number(value: float | int) -> str:
    if isinstance(value, int):
        return f"{value:,}"
    if math.isnan(value):
        return "nan"
    return f"{value:,.4g}" if abs(value) < 1e4 else f"{value:,.0f}"


def _is_stats(value: Any) -> bool:
    return isinstance(value, Mapping) and "p50" in value and "p99" in value


def _compact(value: Any) -> str:
    """Any value in a few characters: numbers rounded, tables as ``key value`` pairs."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, int | float):
        return _number(value)
    if isinstance(value, str):
        return value
    if _is_stats(value):
        keys = [k for k in _STATS if k in value]
        return " / ".join(_compact(value[k]) for k in keys) + f" ({' / '.join(keys)}" + (
            f", n {_compact(value['n'])})" if "n" in value else ")")
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {_compact(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return "; ".join(_compact(v) for v in value)
    return str(value)


def cell(value: Any) -> str:
    """A value as a table cell: numbers rounded, a distribution as p50 / p99 / max."""
    text = _compact(value).replace("|", "\\|").replace("\n", " ")
    return text if len(text) <= _WIDE else text[:_WIDE - 1].rstrip() + "…"


def _rows(key: str, value: Any) -> list[tuple[str, Any]]:
    """A nested table's figures as rows of their own (``a.b``, one level), a distribution
    as one row; what is deeper goes in the row's cell."""
    if isinstance(value, Mapping) and value and not _is_stats(value):
        return [(f"{key}.{k}", v) for k, v in value.items()]
    return [(key, value)]


def figures_table(figures: Mapping[str, Any]) -> list[str]:
    """One row per figure: its key (units in its name) and its value."""
    rows = ["| figure | value |", "|---|---|"]
    rows += [f"| `{key}` | {cell(value)} |" for k, v in figures.items() for key, value in _rows(k, v)]
    return rows


def replace_block(text: str, name: str, body: Sequence[str]) -> str:
    """``text`` with the block ``name`` holding ``body`` (lines), added at the end if new."""
    begin, end = begin_marker(name), end_marker(name)
    block = "\n".join([begin, *body, end])
    starts, ends = text.count(begin), text.count(end)
    if starts == 0 and ends == 0:
        return text.rstrip("\n") + "\n\n" + block + "\n"
    if starts != 1 or ends != 1 or text.index(begin) > text.index(end):
        raise InputError(f"results file: block {name!r} must be one '{begin}' line followed by one "
                         f"'{end}' line (found {starts} and {ends}); mend it by hand or delete both")
    i, j = text.index(begin), text.index(end) + len(end)
    return text[:i] + block + text[j:]


def check(path: str | os.PathLike[str]) -> None:
    """Before a long measurement: the file can be read and written, its blocks well formed."""
    p = Path(path)
    if not p.parent.is_dir():
        raise InputError(f"--results {p}: no such folder {p.parent}")
    if p.exists():
        if not os.access(p, os.R_OK | os.W_OK):
            raise InputError(f"--results {p}: not readable and writable")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"--results {p}: cannot read it ({exc})") from None
        for name in _block_names(text):
            replace_block(text, name, [])


def _block_names(text: str) -> list[str]:
    return [line[len("<!-- begin "):-len(" -->")] for line in text.splitlines()
            if line.startswith("<!-- begin ") and line.endswith(" -->")]


def write_blocks(path: str | os.PathLike[str], blocks: Mapping[str, Sequence[str]]) -> Path:
    """Rewrite the named blocks of the Markdown file ``path`` (made if missing), atomically."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8") if p.exists() else "# Results\n"
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--results {p}: cannot read it ({exc})") from None
    for name, body in blocks.items():
        text = replace_block(text, name, body)
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:
        raise InputError(f"--results {p}: cannot write it ({exc.strerror})") from None
    return p
