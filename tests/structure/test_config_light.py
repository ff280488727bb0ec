"""Loading a config imports no planner, bus, simulator or numeric library: every section
lives in a light module of its own package (hil.platformconfig, trajectories.shapes, ...).
A fresh interpreter, so nothing imported by other tests can hide an import."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("ruckig", "can", "canopen", "pybullet", "pymavlink", "numpy", "matplotlib", "scipy")
PROBE = f"""
import json, sys
from hil.config import load_config
cfg = load_config(None)
assert cfg.spiral.turns > 0 and cfg.can.drive == ()
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r})))
"""


def test_loading_the_config_imports_nothing_heavy() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


def test_the_platform_model_loads_without_the_config_aggregate() -> None:
    probe = ("import sys, hil.geometry, hil.kinematics, hil.workspace, hil.statics, hil.sizing; "
             "print('hil.config' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
