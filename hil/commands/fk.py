"""``stewart-hil fk``: the pose for six leg lengths, or why there is none."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from hil.commands.inputs import config_and_platform, parse_numbers
from hil.errors import EXIT_OK, EXIT_UNREACHABLE
from hil.kinematics import forward_kinematics, forward_kinematics_result
from hil.workspace import evaluate, violations

# Below this a printed value is rounding noise of the solver (its tolerance is 1e-9 m):
# printed as 0 rather than as -0.000000000.
_NOISE = 5e-10


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--legs", required=True, metavar="l1,...,l6", help="leg lengths in metres")
    p.add_argument("--euler", choices=["zyx", "xyz"], help="rotation order (default: config)")
    p.add_argument("--degrees", action="store_true", help="print angles in degrees")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    _, platform = config_and_platform(args, args.euler)
    legs = parse_numbers(args.legs, 6, "--legs")
    res = forward_kinematics_result(platform, legs)
    pose = forward_kinematics(platform, legs) if not res.converged else res.pose
    # The legs close the platform, but lengths past the actuators' travel (or a pose
    # past the joint cones) are no pose this machine can take: said, as ik says it.
    found = violations(evaluate(platform, np.asarray(pose, dtype=np.float64)[None, :]))
    values = [float(v) if abs(v) >= _NOISE else 0.0 for v in pose]
    if args.degrees:
        values[3:] = [math.degrees(a) for a in values[3:]]
    unit = "deg" if args.degrees else "rad"
    if args.json:
        print(json.dumps({"pose": values, "angle_unit": unit, "iterations": res.iterations,
                          "residual_m": res.residual_m, "reachable": not found,
                          "violations": [
                              {"leg": v.leg, "quantity": v.quantity, "value": v.value,
                               "limit": v.limit, "margin": v.margin, "unit": v.unit}
                              for v in found]}))
    else:
        names = ["x_m", "y_m", "z_m", f"roll_{unit}", f"pitch_{unit}", f"yaw_{unit}"]
        print("  ".join(f"{n}={v:.9f}" for n, v in zip(names, values, strict=True)))
        print(f"converged in {res.iterations} iterations, leg residual {res.residual_m:.2e} m")
        for v in found:
            print(f"outside the workspace: {v.describe()}")
    return EXIT_UNREACHABLE if found else EXIT_OK
