"""``aliv params CONNECTION list|get NAME|set NAME VALUE|push FILE``: vehicle parameters.

``list`` and ``get`` only read. ``set`` reports the value the vehicle kept (exit 1 when it is
not the one asked for). ``push`` checks the whole file against the vehicle first (a bad file
or an unknown parameter: exit 2, nothing sent), sets what differs, reads every entry back and
prints a table (exit 1 if any differs or did not answer).
"""

from __future__ import annotations

import argparse
import math
import sys

from groundstation.cli.commands.common import print_json
from groundstation.link.connection import Link, LinkConfig
from groundstation.link.protocol import load_signing_key
from groundstation.params import (
    INT_TYPES,
    TYPE_NAMES,
    ParamClient,
    ParamError,
    ParamsConfig,
    find_vehicle,
    format_value,
    push,
    read_param_file,
    same_value,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print JSON")
    common.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing passphrase file: sign everything sent")
    common.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="wait at most S seconds for the vehicle (default 10)")
    common.add_argument("--sysid", type=int, metavar="N",
                        help="the vehicle's system id (default: the first heard)")
    p = sub.add_parser("params", help="read and write the vehicle's parameters")
    p.add_argument("connection", help="udpin:HOST:PORT, udpout:..., tcp:..., tcpin:... or "
                   "DEVICE,BAUD")
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    actions.add_parser("list", parents=[common], help="all parameters").set_defaults(run=run)
    get = actions.add_parser("get", parents=[common], help="one parameter")
    get.add_argument("name")
    get.set_defaults(run=run)
    put = actions.add_parser("set", parents=[common], help="set one parameter")
    put.add_argument("name")
    put.add_argument("value", type=float)
    put.set_defaults(run=run)
    file = actions.add_parser("push", parents=[common],
                              help="set a parameter file (NAME VALUE lines or QGC .params) "
                                   "and verify by reading back")
    file.add_argument("file")
    file.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ParamError(f"--timeout {args.timeout}: expected a positive number of seconds")
    entries = read_param_file(args.file) if args.action == "push" else None  # before any I/O
    key = load_signing_key(args.signing_key) if args.signing_key else None
    link = Link(LinkConfig(args.connection, signing_key=key, rates_hz={}))
    try:
        target = find_vehicle(link, args.timeout, args.sysid)
        client = ParamClient(link, target, ParamsConfig(timeout_s=args.timeout))
        if args.action == "list":
            return _list(client, args)
        if args.action == "get":
            return _get(client, args)
        if args.action == "set":
            return _set(client, args)
        return _push(client, entries or [], args)
    finally:
        link.close()


def _list(client: ParamClient, args: argparse.Namespace) -> int:
    params = client.fetch_all()
    ordered = sorted(params.values(), key=lambda p: p.name)
    if args.json:
        print_json({"sysid": client.target.sysid, "compid": client.target.compid,
                    "count": len(ordered),
                    "params": {p.name: _json_value(p.value, p.param_type) for p in ordered},
                    "types": {p.name: TYPE_NAMES.get(p.param_type, str(p.param_type))
                              for p in ordered}})
        return 0
    width = max((len(p.name) for p in ordered), default=4)
    for p in ordered:
        print(f"{p.name:<{width}}  {p.text:>14}  {TYPE_NAMES.get(p.param_type, p.param_type)}")
    print(f"{len(ordered)} parameters of system {client.target.sysid}")
    return 0


def _get(client: ParamClient, args: argparse.Namespace) -> int:
    p = client.get(args.name)
    if args.json:
        print_json({"name": p.name, "value": _json_value(p.value, p.param_type),
                    "type": TYPE_NAMES.get(p.param_type, str(p.param_type))})
    else:
        print(f"{p.name} = {p.text}")
    return 0


def _set(client: ParamClient, args: argparse.Namespace) -> int:
    before = client.get(args.name)
    after = client.set(args.name, args.value, before.param_type)
    kept = same_value(args.value, after.value, after.param_type)
    if args.json:
        print_json({"name": after.name,
                    "requested": _json_value(args.value, after.param_type),
                    "before": _json_value(before.value, before.param_type),
                    "value": _json_value(after.value, after.param_type), "accepted": kept})
    elif kept:
        print(f"{after.name}: {before.text} -> {after.text}")
    else:
        print(f"{after.name}: asked {format_value(args.value, after.param_type)}, the vehicle "
              f"kept {after.text} (was {before.text})")
    if not kept:
        sys.stderr.write(f"aliv params: {after.name}: the vehicle kept {after.text}, not "
                         f"{format_value(args.value, after.param_type)}\n")
    return 0 if kept else 1


def _push(client: ParamClient, entries: list[tuple[str, float]],
          args: argparse.Namespace) -> int:
    results = push(client, entries)
    bad = [r for r in results if not r.ok]
    if args.json:
        print_json({"sysid": client.target.sysid, "ok": not bad, "params": [
            {"name": r.name, "wanted": _json_value(r.wanted, r.param_type),
             "before": _json_value(r.before, r.param_type),
             "after": None if r.after is None else _json_value(r.after, r.param_type),
             "status": r.status} for r in results]})
    else:
        width = max(len(r.name) for r in results)
        print(f"{'NAME':<{width}}  {'FILE':>14}  {'BEFORE':>14}  {'AFTER':>14}  STATUS")
        for r in results:
            after = "-" if r.after is None else format_value(r.after, r.param_type)
            print(f"{r.name:<{width}}  {format_value(r.wanted, r.param_type):>14}  "
                  f"{format_value(r.before, r.param_type):>14}  {after:>14}  {r.status}")
        print(f"{len(results) - len(bad)} of {len(results)} parameters verified"
              + (f"; {len(bad)} differ" if bad else ""))
    return 1 if bad else 0


def _json_value(value: float, param_type: int) -> float | int | None:
    if not math.isfinite(value):
        return None
    return int(value) if param_type in INT_TYPES else value
