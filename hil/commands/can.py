"""``stewart-hil can scan|probe``: find the drives on a bus, and see what bring-up would do.

Both are read-only (``probe --configure`` writes the bring-up's configuration,
nothing more): no NMT command is sent, nothing is enabled, nothing moves.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from hil.commands.inputs import config_and_platform
from hil.errors import InputError
from hil.scheduler import check_rate


def _bus_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", help="python-can interface (default: [can] interface)")
    p.add_argument("--channel", help="python-can channel")
    p.add_argument("--bitrate", type=int, help="bit/s")
    p.add_argument("--can-opt", action="append", metavar="KEY=VALUE", dest="can_opt",
                   help="an option passed to python-can's Bus (repeatable)")
    p.add_argument("--json", action="store_true", help="JSON instead of a table")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="can_command", metavar="scan|probe", parser_class=type(p))
    sub.required = True
    s = sub.add_parser("scan", help="the nodes on a bus: boot-ups, heartbeats, SDO 0x1000, LSS")
    _bus_arguments(s)
    s.add_argument("--listen", type=float, default=1.5, metavar="S",
                   help="listen for boot-ups and heartbeats this long first (default 1.5 s)")
    s.add_argument("--no-lss", action="store_true", help="skip the LSS fast scan")
    r = sub.add_parser("probe", help="identity and every object bring-up touches, with what it would do")
    _bus_arguments(r)
    r.add_argument("--node", type=int, action="append", metavar="N",
                   help="the node to probe (repeatable; default: every node of [can] node_ids)")
    r.add_argument("--rate", type=float, metavar="HZ", help="the tick rate the plan is for (default: "
                   "[scheduler] rate_hz)")
    r.add_argument("--configure", action="store_true",
                   help="also write the bring-up's configuration (PRE-OPERATIONAL objects only; "
                        "no NMT start, nothing enabled)")


def _settings(args: argparse.Namespace, config: Any) -> Any:
    from hil.canmaster.bus import parse_can_opts, resolve_settings  # lazy: python-can

    opts: dict[str, Any] = {k: getattr(args, k) for k in ("interface", "channel", "bitrate")
                            if getattr(args, k) is not None}
    if args.can_opt:
        opts["can_opts"] = parse_can_opts(args.can_opt)
    return resolve_settings(config.can, opts)


def run(args: argparse.Namespace) -> int:
    config, _ = config_and_platform(args)
    settings = _settings(args, config)
    if args.can_command == "scan":
        return _scan(args, config, settings)
    return _probe(args, config, settings)


def _scan(args: argparse.Namespace, config: Any, settings: Any) -> int:
    from hil.canmaster.scan import scan  # lazy: canopen

    if not 0 <= args.listen <= 60:
        raise InputError(f"--listen {args.listen:g}: must be 0..60 s")
    res = scan(settings, listen_s=args.listen, lss=not args.no_lss, sdo_timeout_s=config.can.sdo_timeout_s)
    data = res.as_dict()
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    wanted = set(config.can.node_ids)
    print(f"can scan on {data['bus']}: {len(data['nodes'])} node(s)")
    print(f"  {'node':>4}  {'found by':<22} {'NMT':<16} {'device':<10} {'vendor':<10} {'product':<10} "
          f"{'revision':<10} {'serial':<10} note")
    for f in data["nodes"]:
        note = []
        if f["node"] in wanted:
            note.append("in [can] node_ids")
        if f.get("own_drive") == "true":
            note.append("stewart-hil drive")
        if f["cia402"] is False:
            note.append("not CiA 402")
        if f["sdo_abort"]:
            note.append(f"SDO abort {f['sdo_abort']}")
        print(f"  {f['node']:>4}  {','.join(f['found_by']):<22} {f['nmt_state'] or '-':<16} "
              f"{f['device_type'] or '-':<10} {f.get('vendor_id') or '-':<10} "
              f"{f.get('product_code') or '-':<10} "
              f"{f.get('revision') or '-':<10} {f.get('serial') or '-':<10} {'; '.join(note)}")
    missing = sorted(wanted - {f["node"] for f in data["nodes"]})
    if missing:
        print(f"  not found: node(s) {', '.join(map(str, missing))} of [can] node_ids")
    lss = data["lss"]
    if lss.get("ran"):
        if lss.get("error"):
            print(f"  LSS fast scan: {lss['error']}")
        elif lss.get("unconfigured"):
            for u in lss["unconfigured"]:
                print(f"  LSS: a node without a node id: vendor {u['vendor_id']} product {u['product_code']} "
                      f"revision {u['revision']} serial {u['serial']} (set its id with an LSS tool)")
        else:
            print("  LSS fast scan: no node without a node id answered")
    if data["error_frames"]["total"]:
        print(f"  error frames: {data['error_frames']}")
    return 0


def _probe(args: argparse.Namespace, config: Any, settings: Any) -> int:
    from hil.canmaster.scan import probe  # lazy: canopen

    rate = check_rate(config.scheduler.rate_hz if args.rate is None else float(args.rate))
    nodes = args.node or list(config.can.node_ids)
    reports = [probe(settings, config, n, 1.0 / rate, configure=args.configure) for n in nodes]
    if args.json:
        print(json.dumps(reports, indent=2))
        return 0
    for r in reports:
        ident = r["identity"]
        print(f"node {r['node']} (leg {r['leg']}) on {r['bus']}: vendor {ident['vendor_id']} product "
              f"{ident['product_code']} revision {ident['revision']} serial {ident['serial']}"
              + (" (a stewart-hil drive)" if ident["own_drive"] == "true" else ""))
        print(f"  device type {ident['device_type']}, modes {r['supported_modes']} (CSP "
              f"{'yes' if r['csp'] else 'NO'}, homing {'yes' if r['homing_mode'] else 'no'}); units: "
              f"{r['units']}; reference: {r['homing']}")
        print(f"  position actual {r['position_actual_counts']} counts = {r['position_stroke_mm']:.3f} mm "
              f"of stroke: {r['reference']}")
        guards = r["stops_by_itself_via"]
        print("  stops by itself if the master is lost via: " + (", ".join(guards) if guards else
              "NOTHING (bring-up refuses it unless [can] accept_unguarded_drives = true)"))
        print(f"  {'object':<11} {'policy':<9} {'current':<22} {'planned':<22} bring-up would   (what for)")
        for o in r["objects"]:
            print(f"  {o['key']:<11} {o['policy']:<9} {o['current']:<22} {o['planned']:<22} "
                  f"{o['action']:<16} ({o['what']})")
        if "configured" in r:
            print(f"  configured: {len(r['configured']['written'])} objects written; "
                  + ("; ".join(r["configured"]["warnings"]) or "no warnings"))
    return 0
