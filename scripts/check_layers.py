"""The import contract of stewart-hil, checked by ``make lint``.

    python scripts/check_layers.py [--write-baseline]

Every module of the product packages belongs to one layer (``LAYERS``, lowest first).
A module may import its own layer and the layers below it, never one above; the lab
(benchmarks, soak, fault injection, measurements) is the top layer, so no product module
imports it. Within the backends, siblings that must stay apart (``APART``: the drives'
firmware, the twin and the CAN master) do not import each other at module level.
Module-level imports form no cycle. A function-local import carries a
``# lazy: <dependency>`` comment on its line or the one above, naming the heavy
optional dependency it defers (``HEAVY``), and closes no cycle: a local import kept
only to dodge one is a finding.

The product's tests import no lab module either: the lab's own tests are in
tests/lab/. ``scripts/layers-baseline.txt`` lists findings the tree is allowed to keep
(none today): ``make lint`` fails on any finding that is not in it (a new upward
import, a new cycle, an unexplained local import) and on any line of it that no
longer occurs (the baseline only shrinks). Findings name modules, not
line numbers, so unrelated edits do not disturb them. Only the source is parsed; nothing is imported.
"""

from __future__ import annotations

import ast
import fnmatch
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / "scripts" / "layers-baseline.txt"
PACKAGES = ("hil", "trajectories", "sim", "firmware_proto", "lab")

# Lowest first. The longest matching pattern decides a module's layer.
LAYERS: list[tuple[str, list[str]]] = [
    ("base", ["hil.errors", "hil.configbase"]),
    ("model", ["hil.platformconfig", "hil.geometry", "hil.rotation", "hil.kinematics",
               "hil.workspace", "hil.statics", "hil.sizing"]),
    ("plan", ["trajectories", "trajectories.*"]),
    ("settings", ["hil.realtime", "hil.clock", "hil.stopflag", "hil.loopconfig", "hil.config",
                  "hil.canmaster.canconfig", "hil.canmaster.units",
                  "hil.mavlink.mavconfig", "hil.mavlink.cueing", "sim.simconfig"]),
    ("seam", ["hil.backends", "hil.backends.base", "hil.faults"]),
    ("backends", ["hil.backends.*", "hil.canmaster", "hil.canmaster.*", "sim", "sim.*",
                  "firmware_proto", "firmware_proto.*"]),
    ("bridge", ["hil", "hil.scheduler", "hil.guard", "hil.pwm", "hil.telemetry", "hil.motion",
                "hil.runloop", "hil.plots", "hil.mavlink", "hil.mavlink.*"]),
    ("testing", ["hil.testing", "hil.testing.*"]),  # only tests and the lab import it
    ("commands", ["hil.cli", "hil.commands", "hil.commands.*"]),
    ("lab", ["lab", "lab.*"]),
]
APART = [("firmware_proto*", "sim*"), ("firmware_proto*", "hil.canmaster*"),
         ("sim*", "hil.canmaster*"), ("hil.backends.mirror", "sim*"),
         ("hil.backends.mirror", "hil.canmaster*")]
HEAVY = ("pybullet", "python-can", "canopen", "ruckig", "pymavlink", "matplotlib", "drive-core")


def layer(module: str) -> int | None:
    hits = [(len(g), i) for i, (_, globs) in enumerate(LAYERS) for g in globs
            if fnmatch.fnmatchcase(module, g)]
    return max(hits)[1] if hits else None


def modules(root: Path) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = f.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return found


def findings(root: Path) -> set[str]:
    files = modules(root)

    def resolve(name: str) -> str:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name

    out: set[str] = set()
    graph: dict[str, set[str]] = {m: set() for m in files}
    local_edges: list[tuple[str, str]] = []
    for m, f in files.items():
        text = f.read_text()
        lines, tree = text.splitlines(), ast.parse(text, str(f))
        in_function = {id(n) for d in ast.walk(tree)
                       if isinstance(d, ast.FunctionDef | ast.AsyncFunctionDef) for n in ast.walk(d)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            local = id(node) in in_function
            targets = {resolve(n) for n in names} - {"", m}
            if local:
                said = " ".join(lines[max(0, node.lineno - 2):node.lineno])
                if not any(f"lazy: {h}" in said for h in HEAVY):
                    what = ", ".join(sorted(targets)) or names[0].split(".")[0]
                    out.add(f"{m}: function-local import of {what} without '# lazy: <dependency>'")
            for t in targets:
                lm, lt = layer(m), layer(t)
                if lm is None or lt is None:
                    out.add(f"{m if lm is None else t}: in no layer")
                elif lt > lm:
                    out.add(f"{m} ({LAYERS[lm][0]}) imports {t} ({LAYERS[lt][0]}): upwards")
                elif (lt == lm and not local
                      and any(fnmatch.fnmatchcase(m, a) and fnmatch.fnmatchcase(t, b) for a, b in APART)):
                    out.add(f"{m} imports its sibling {t} at module level")
                if local:
                    local_edges.append((m, t))
                else:
                    graph[m].add(t)

    def path(a: str, b: str) -> list[str] | None:
        seen, todo = {a: [a]}, [a]
        while todo:
            v = todo.pop()
            for w in sorted(graph[v]):
                if w not in seen:
                    seen[w] = [*seen[v], w]
                    todo.append(w)
        return seen.get(b)

    for m in files:
        for t in graph[m]:
            back = path(t, m)
            if back and m == min([m, *back]):
                out.add("cycle: " + " -> ".join([m, *back]))
    for m, t in local_edges:
        if back := path(t, m):
            out.add(f"{m}: function-local import of {t} dodges the cycle {' -> '.join([m, *back])}")
    return out


def test_findings(root: Path) -> set[str]:
    """The product's tests (all of tests/ but tests/lab/) import no lab module: the lab's
    own tests live in tests/lab/."""
    out: set[str] = set()
    for f in sorted((root / "tests").rglob("*.py")):
        rel = f.relative_to(root)
        if rel.parts[:2] == ("tests", "lab"):
            continue
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) and node.module
                     and not node.level else [])
            if any(n == "lab" or n.startswith("lab.") for n in names):
                out.add(f"{rel.as_posix()}: a product test imports the lab ({names[0]})")
    return out


def main(argv: list[str]) -> int:
    found = findings(ROOT) | test_findings(ROOT)
    if "--write-baseline" in argv:
        BASELINE.write_text("".join(f"{f}\n" for f in sorted(found)))
        print(f"layers: {len(found)} findings written to {BASELINE.relative_to(ROOT)}")
        return 0
    known = {line for line in BASELINE.read_text().splitlines() if line and not line.startswith("#")} \
        if BASELINE.exists() else set()
    new, gone = sorted(found - known), sorted(known - found)
    for f in new:
        print(f"layers: {f}")
    for f in gone:
        print(f"layers: fixed, take it out of {BASELINE.relative_to(ROOT)}: {f}")
    if new or gone:
        return 1
    print(f"layers: {len(modules(ROOT))} modules; no finding beyond the {len(known)} of the baseline")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
