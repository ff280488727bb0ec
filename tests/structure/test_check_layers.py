"""scripts/check_layers.py: the import contract finds what it is there to find.

Each test writes a small tree of the project's package names to tmp_path and runs the
checker's ``findings`` on it; the last one runs it on this checkout against its baseline.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]


def _checker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_layers", REPO / "scripts" / "check_layers.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    for pkg in ("hil", "trajectories", "sim", "firmware_proto"):
        (root / pkg).mkdir(exist_ok=True)
        (root / pkg / "__init__.py").touch()
    return root


def test_a_clean_tree_has_no_findings(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "hil/errors.py": "",
        "hil/geometry.py": "from hil.errors import X\n",
        "trajectories/planner.py": "import hil.geometry\n",
        "hil/runloop.py": "from trajectories.planner import plan\n"
                          "def f():\n    import pybullet  # lazy: pybullet, a heavy optional dependency\n",
    })
    assert _checker().findings(root) == set()


def test_an_upward_import_and_the_lab_from_the_product_are_found(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "hil/geometry.py": "from hil.runloop import Runner\n",
        "hil/runloop.py": "from lab.bench import timing\n",
        "lab/bench/__init__.py": "",
    })
    got = _checker().findings(root)
    assert "hil.geometry (model) imports hil.runloop (bridge): upwards" in got
    assert "hil.runloop (bridge) imports lab.bench (lab): upwards" in got


def test_a_product_test_that_imports_the_lab_is_found(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "tests/can/test_x.py": "from lab.bench import canmaster\n",
        "tests/lab/test_y.py": "import lab.soak.run\n",
    })
    assert _checker().test_findings(root) == {
        "tests/can/test_x.py: a product test imports the lab (lab.bench)"}


def test_a_cycle_and_a_local_import_that_dodges_one_are_found(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "trajectories/a.py": "import trajectories.b\n",
        "trajectories/b.py": "import trajectories.a\n",
        "hil/geometry.py": "import hil.rotation\n",
        "hil/rotation.py": "def f():\n    import hil.geometry  # lazy: ruckig\n",
    })
    got = _checker().findings(root)
    assert "cycle: trajectories.a -> trajectories.b -> trajectories.a" in got
    assert ("hil.rotation: function-local import of hil.geometry dodges the cycle "
            "hil.rotation -> hil.geometry -> hil.rotation") in got


def test_a_local_import_without_its_reason_and_siblings_that_must_stay_apart(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "hil/motion.py": "def f():\n    import json\n",
        "sim/twin.py": "from hil.canmaster import cycle\n",
        "hil/canmaster/__init__.py": "",
        "hil/canmaster/cycle.py": "",
    })
    got = _checker().findings(root)
    assert "hil.motion: function-local import of json without '# lazy: <dependency>'" in got
    assert "sim.twin imports its sibling hil.canmaster.cycle at module level" in got


def test_this_checkout_keeps_to_its_baseline() -> None:
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "check_layers.py")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "no finding beyond" in p.stdout
