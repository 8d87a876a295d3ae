"""``aliv params CONNECTION list|get NAME|set NAME VALUE|save FILE|diff FILE|push FILE``.

``list``, ``get``, ``save`` and ``diff`` only read. ``set`` reports the value the vehicle kept
(exit 1 when it is not the one asked for). ``save`` writes QGroundControl's ``.params`` with
the vehicle's system and component ids and types. ``diff`` lists what differs between a file
and the vehicle (exit 1 when the vehicle does not hold the file's values and types; the
parameters a file leaves out are listed but do not count). ``push`` reads QGroundControl,
MAVProxy and Mission Planner files; it checks the whole file against the vehicle first (a bad
file, an unknown parameter, a QGroundControl file for another system or component or with
other types unless ``--force``: exit 2, nothing sent), sets what differs, reads every entry
back and prints a table (exit 1 if any differs or did not answer).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.common import print_json

if TYPE_CHECKING:  # imported where used: the link brings pymavlink and numpy, --help need not
    from groundstation.parameters.client import DiffRow, ParamClient
    from groundstation.parameters.files import ParamFile


def add_parser(sub: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print JSON")
    common.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing passphrase file: sign everything sent")
    common.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="wait at most S seconds for the vehicle (default 10)")
    common.add_argument("--sysid", type=int, metavar="N",
                        help="the vehicle's system id (default: the first heard)")
    p = sub.add_parser("params")
    p.add_argument("connection", help="udpin:HOST:PORT, udpout:..., tcp:..., tcpin:..., "
                   "HOST:PORT (udpin, as pymavlink and MAVProxy read it) or DEVICE,BAUD")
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
    save = actions.add_parser("save", parents=[common],
                              help="write all parameters to FILE in QGroundControl's .params "
                                   "format (the vehicle's ids and types)")
    save.add_argument("file")
    save.set_defaults(run=run)
    compare = actions.add_parser("diff", parents=[common],
                                 help="list what differs between FILE (QGroundControl, "
                                      "MAVProxy or Mission Planner) and the vehicle")
    compare.add_argument("file")
    compare.set_defaults(run=run)
    file = actions.add_parser("push", parents=[common],
                              help="set a parameter file (QGroundControl .params, MAVProxy "
                                   "NAME VALUE or Mission Planner NAME,VALUE) and verify by "
                                   "reading back")
    file.add_argument("file")
    file.add_argument("--force", action="store_true",
                      help="push a QGroundControl file meant for another system or component "
                           "id, or with other types, anyway (to this vehicle, with its types)")
    file.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.link.connection import Link, LinkConfig
    from groundstation.link.protocol import load_signing_key
    from groundstation.parameters.client import (
        ParamClient,
        ParamError,
        ParamsConfig,
        find_vehicle,
        load_file,
    )

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ParamError(f"--timeout {args.timeout}: expected a positive number of seconds")
    pfile = load_file(args.file) if args.action in ("push", "diff") else None  # before I/O
    if args.action == "save":
        _check_output(Path(args.file))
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
        if args.action == "save":
            return _save(client, args)
        assert pfile is not None
        if args.action == "diff":
            return _diff(client, pfile, args)
        return _push(client, pfile, args)
    finally:
        link.close()


def _check_output(path: Path) -> None:
    from groundstation.parameters.client import ParamError

    if path.is_dir():
        raise ParamError(f"{path}: is a directory; expected a file to write")
    if not path.parent.is_dir():
        raise ParamError(f"{path}: no directory {path.parent} to write it in")


def _list(client: ParamClient, args: argparse.Namespace) -> int:
    from groundstation.parameters.client import TYPE_NAMES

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
    from groundstation.parameters.client import TYPE_NAMES

    p = client.get(args.name)
    if args.json:
        print_json({"name": p.name, "value": _json_value(p.value, p.param_type),
                    "type": TYPE_NAMES.get(p.param_type, str(p.param_type))})
    else:
        print(f"{p.name} = {p.text}")
    return 0


def _set(client: ParamClient, args: argparse.Namespace) -> int:
    from groundstation.parameters.client import format_value, same_value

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


def _save(client: ParamClient, args: argparse.Namespace) -> int:
    from flightdata.mavlink.dialect import mavlink
    from groundstation.parameters.client import ParamError, params_file_text

    params = client.fetch_all()
    t = client.target
    try:
        autopilot = mavlink.enums["MAV_AUTOPILOT"][t.autopilot].name
    except KeyError:
        autopilot = f"MAV_AUTOPILOT {t.autopilot}"
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    text = params_file_text(params, t, [
        f"Saved by aliv params save from {args.connection}, {now}",
        f"Autopilot: {autopilot}, system {t.sysid}, component {t.compid}"])
    path = Path(args.file)
    tmp = path.with_name(path.name + ".part")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ParamError(f"{path}: cannot write ({exc.strerror or exc})") from None
    if args.json:
        print_json({"file": str(path), "format": "qgc", "sysid": t.sysid, "compid": t.compid,
                    "count": len(params)})
    else:
        print(f"saved {len(params)} parameters of system {t.sysid} (component {t.compid}) "
              f"to {path} (QGroundControl's .params format)")
    return 0


def _diff(client: ParamClient, pfile: ParamFile, args: argparse.Namespace) -> int:
    from groundstation.parameters.client import diff, target_problems
    from groundstation.parameters.files import type_name

    current = client.fetch_all()
    rows = diff(current, pfile)
    counted = [r for r in rows if r.counts]
    notes = target_problems(pfile, client.target)
    if args.json:
        print_json({"sysid": client.target.sysid, "compid": client.target.compid,
                    "file": pfile.path, "format": pfile.format,
                    "file_sysids": pfile.sysids, "file_compids": pfile.compids,
                    "file_count": len(pfile.entries), "vehicle_count": len(current),
                    "same": len(pfile.entries) - len(counted), "notes": notes,
                    "differences": [_diff_json(r) for r in rows]})
        return 1 if counted else 0
    if rows:
        width = max(max(len(r.name) for r in rows), 4)
        print(f"{'NAME':<{width}}  {'VEHICLE':>14}  {'FILE':>14}  STATUS")
        for r in rows:
            vehicle = "-" if r.vehicle is None else r.vehicle.text
            kind = r.vehicle.param_type if r.vehicle is not None else None
            file = "-" if r.file is None else _file_text(r.file.value, kind, r.file)
            status = r.status
            if status == "type differs":
                status += (f" ({type_name(r.file.param_type)} in the file, "  # type: ignore[union-attr]
                           f"{type_name(kind)} on the vehicle)")
            print(f"{r.name:<{width}}  {vehicle:>14}  {file:>14}  {status}")
    by = {s: sum(1 for r in rows if r.status == s) for s in
          ("differs", "type differs", "not on the vehicle", "not in the file")}
    parts = [f"{n} {s}" for s, n in by.items() if n]
    print(f"{pfile.path} ({pfile.format_name}, {len(pfile.entries)} parameters) against "
          f"system {client.target.sysid} ({len(current)} parameters): "
          f"{len(pfile.entries) - len(counted)} the same"
          + ("; " + ", ".join(parts) if parts else ""))
    for note in notes:
        print(f"note: {note}")
    return 1 if counted else 0


def _diff_json(r: DiffRow) -> dict:
    from groundstation.parameters.files import type_name

    v, f = r.vehicle, r.file
    kind = v.param_type if v is not None else (f.param_type if f is not None else None)
    return {"name": r.name, "status": r.status,
            "vehicle": None if v is None else _json_value(v.value, v.param_type),
            "file": None if f is None else _file_json(f.value, kind),
            "vehicle_type": None if v is None else type_name(v.param_type),
            "file_type": None if f is None or f.param_type is None else type_name(f.param_type)}


def _file_text(value: float, vehicle_type: int | None, entry) -> str:
    """A file's value in the vehicle's terms; a fraction where the vehicle has an integer
    shows as the fraction it is."""
    from groundstation.parameters.client import INT_TYPES, format_value

    kind = vehicle_type if vehicle_type is not None else (entry.param_type or 9)
    if kind in INT_TYPES and math.isfinite(value) and value != int(value):
        return f"{value:.7g}"
    return format_value(value, kind)


def _file_json(value: float, vehicle_type: int | None) -> float | int | None:
    from groundstation.parameters.client import INT_TYPES

    if vehicle_type in INT_TYPES and math.isfinite(value) and value != int(value):
        return value
    return _json_value(value, vehicle_type if vehicle_type is not None else 9)


def _push(client: ParamClient, pfile: ParamFile, args: argparse.Namespace) -> int:
    from groundstation.parameters.client import (
        ParamError,
        format_value,
        push,
        target_problems,
        type_problems,
    )

    problems = target_problems(pfile, client.target)
    if problems and not args.force:
        raise ParamError("; ".join(problems) + ": nothing sent (--force pushes it anyway)")
    for problem in problems:
        sys.stderr.write(f"aliv params: --force: {problem}; pushing it to system "
                         f"{client.target.sysid}\n")
    current = client.fetch_all()
    wrong = type_problems(current, pfile.types())
    if wrong and not args.force:
        raise ParamError(f"{pfile.path}: its types are not the vehicle's: " + "; ".join(wrong)
                         + " (QGroundControl would skip those lines): nothing sent (--force "
                         "sets them with the vehicle's types)")
    for problem in wrong:
        sys.stderr.write(f"aliv params: --force: {problem}; set as the vehicle's type\n")
    results = push(client, pfile.values(), current=current)
    bad = [r for r in results if not r.ok]
    if args.json:
        print_json({"sysid": client.target.sysid, "ok": not bad, "format": pfile.format,
                    "params": [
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
    from groundstation.parameters.client import INT_TYPES

    if not math.isfinite(value):
        return None
    return int(value) if param_type in INT_TYPES else value
