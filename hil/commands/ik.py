"""``stewart-hil ik``: leg lengths for poses, with any workspace violations."""

from __future__ import annotations

import argparse
import json

import numpy as np

from hil.commands.inputs import config_and_platform, parse_numbers, read_pose_csv
from hil.errors import EXIT_OK, EXIT_UNREACHABLE, InputError
from hil.kinematics import inverse_kinematics
from hil.workspace import evaluate, violations


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pose", action="append", default=[], metavar="x,y,z,roll,pitch,yaw",
                   help="m and rad (deg with --degrees), translation from home; "
                        "write --pose=-0.01,... for a leading minus")
    p.add_argument("--poses", metavar="FILE.csv", help="one pose per row")
    p.add_argument("--euler", choices=["zyx", "xyz"], help="rotation order (default: config)")
    p.add_argument("--degrees", action="store_true", help="angles in degrees")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    _, platform = config_and_platform(args, args.euler)
    poses = [parse_numbers(s, 6, "--pose") for s in args.pose]
    if args.poses:
        poses += read_pose_csv(args.poses)
    if not poses:
        raise InputError("ik: give at least one --pose x,y,z,roll,pitch,yaw or --poses FILE.csv")
    q = np.array(poses, dtype=np.float64)
    if args.degrees:
        q[:, 3:] = np.radians(q[:, 3:])
    lengths = inverse_kinematics(platform, q)
    report = evaluate(platform, q)
    found = violations(report)
    if args.json:
        out = []
        for i in range(q.shape[0]):
            out.append({
                "pose": q[i].tolist(),
                "lengths_m": lengths[i].tolist(),
                "stroke_m": report.stroke_m[i].tolist(),
                "reachable": bool(report.ok[i]),
                "violations": [
                    {"leg": v.leg, "quantity": v.quantity, "value": v.value,
                     "limit": v.limit, "margin": v.margin, "unit": v.unit}
                    for v in found if v.index == i
                ],
            })
        print(json.dumps(out, indent=2))
    else:
        print("pose  " + "  ".join(f"leg{k}_m".rjust(9) for k in range(1, 7)) + "  reachable")
        for i in range(q.shape[0]):
            cells = "  ".join(f"{v:9.6f}" for v in lengths[i])
            print(f"{i:<4}  {cells}  {'yes' if report.ok[i] else 'NO'}")
        for v in found:
            print(f"pose {v.index}: {v.describe()}")
    return EXIT_UNREACHABLE if found else EXIT_OK

