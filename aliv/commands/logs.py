"""``aliv logs CONNECTION list|download``: the vehicle's logs, listed and brought home.

``list`` asks the log protocol (LOG_REQUEST_LIST) and, where the vehicle serves MAVLink FTP,
its log folder too, matching each log to its file by size. ``download N``, ``--latest`` or
``--all`` writes each log to ``-o DIR`` as ``px4-log-<time>-<size>.ulg``: over FTP when the
vehicle serves the file and no ``--rate-limit`` is asked, else over the log protocol; into a
``.part`` file that a later run goes on from; then checks it (the size the vehicle listed, a
ULog that ``aliv info`` opens) and renames it. A log already there in full is not fetched
again. Only reads: nothing on the vehicle changes (LOG_ERASE is never sent).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from aliv.commands.common import load_flight, print_json

if TYPE_CHECKING:  # imported where used: the link brings pymavlink and numpy, --help need not
    from flightdata.mavlink.dialect import MavlinkMessage
    from groundstation.link.ftp_client import FtpClient
    from groundstation.log_download import LogClient, LogEntry

#: a serial link at this baud or slower is a telemetry radio's: the download leaves it room
RADIO_BAUD = 230_400
#: the share of a radio's bytes a download takes by default
RADIO_SHARE = 0.4


def add_parser(sub: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print JSON")
    common.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="wait at most S seconds for the vehicle (default 10)")
    common.add_argument("--sysid", type=int, metavar="N",
                        help="the vehicle's system id (default: the first heard)")
    common.add_argument("--no-ftp", action="store_true",
                        help="the log protocol only (default: MAVLink FTP where the vehicle "
                             "serves its log folder)")
    common.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing passphrase file: sign everything sent")
    p = sub.add_parser("logs")
    p.add_argument("connection", help="udpin:HOST:PORT (PX4 SITL's API link: "
                   "udpin:127.0.0.1:14540; a bare HOST:PORT is udpin too, as pymavlink and "
                   "MAVProxy read it), udpout:..., tcp:... or DEVICE,BAUD")
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    actions.add_parser("list", parents=[common], help="the vehicle's logs, oldest first"
                       ).set_defaults(run=run)
    d = actions.add_parser("download", parents=[common], help="download logs to a folder")
    which = d.add_mutually_exclusive_group(required=True)
    which.add_argument("log", nargs="?", type=int, metavar="ID",
                       help="the log's id (as `aliv logs CONN list` shows it)")
    which.add_argument("--latest", action="store_true", help="the newest log")
    which.add_argument("--all", action="store_true", help="every log")
    d.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="the folder the logs go in (made if missing)")
    d.add_argument("--rate-limit", type=float, metavar="KB/S",
                   help="at most this many kilobytes a second (default: none on a network or "
                        f"USB link; {RADIO_SHARE:.0%} of a radio's, a serial link at "
                        f"{RADIO_BAUD} baud or less)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.link.connection import Link, LinkConfig
    from groundstation.link.ftp_client import FtpClient, FtpError
    from groundstation.link.protocol import load_signing_key
    from groundstation.log_download import LogClient, LogDownloadError, ftp_log_files, match_ftp
    from groundstation.parameters.client import find_vehicle

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout must be a positive number of seconds, got {args.timeout!r}")
    rate = getattr(args, "rate_limit", None)
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"--rate-limit must be a positive number of KB/s, got {rate!r}")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    link = Link(LinkConfig(args.connection, signing_key=key))
    try:
        target = find_vehicle(link, args.timeout, args.sysid)
        heard: dict[str, int] = {}

        def other(msg: MavlinkMessage) -> None:
            heard[msg.get_type()] = heard.get(msg.get_type(), 0) + 1
            link.service(time.monotonic())  # the ground station's heartbeat goes on

        logs = LogClient(link, target.sysid, target.compid, on_other=other)
        ftp = None if args.no_ftp else FtpClient(link, link.mav, target.sysid, target.compid,
                                                 on_other=other)
        entries = logs.list()
        if ftp is not None:
            try:
                entries = match_ftp(entries, ftp_log_files(ftp))
            except FtpError:
                ftp = None  # no FTP here: the log protocol serves alone
        if args.action == "list":
            return _list(args, target.sysid, entries)
        radio = _looks_like_a_radio(link.name, heard)  # with its kind: HOST:PORT is UDP
        limit = rate * 1000 if rate is not None else radio
        try:
            return _download(args, target.sysid, entries, logs, ftp, limit)
        finally:
            logs.end()
    except LogDownloadError as exc:  # the link or the vehicle failed: one line, exit 1
        sys.stderr.write(f"aliv logs: {exc}\n")
        return 1
    finally:
        link.close()


def _looks_like_a_radio(connection: str, heard: dict[str, int]) -> float | None:
    """The default rate limit, bytes/s: a share of a slow serial link's, or of a SiK radio's
    (RADIO_STATUS heard: 57600 baud is theirs); None for a fast link."""
    kind = connection.split(":", 1)[0]
    if kind in ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin"):
        return RADIO_SHARE * 5760 if heard.get("RADIO_STATUS") else None
    _, _, baud_text = connection.partition(",")
    baud = int(baud_text) if baud_text.isdigit() else 57600
    if baud <= RADIO_BAUD or heard.get("RADIO_STATUS"):
        return RADIO_SHARE * baud / 10
    return None


def _list(args: argparse.Namespace, sysid: int, entries: list[LogEntry]) -> int:
    if args.json:
        print_json({"sysid": sysid, "logs": [e.as_dict() for e in entries]})
        return 0
    if not entries:
        print(f"system {sysid}: no logs")
        return 0
    print(f"{'id':>4}  {'last written (UTC)':20}  {'size':>12}  file")
    for e in entries:
        print(f"{e.id:>4}  {e.time:20}  {e.size:>12}  {e.ftp_path or '-'}")
    return 0


def _download(args: argparse.Namespace, sysid: int, entries: list[LogEntry],
              logs: LogClient, ftp: FtpClient | None, rate_limit: float | None) -> int:
    from groundstation.log_download import LogDownloadError

    if not entries:
        raise LogDownloadError(f"system {sysid} has no logs")
    if args.all:
        chosen = entries
    elif args.latest:
        chosen = [entries[-1]]
    else:
        chosen = [e for e in entries if e.id == args.log]
        if not chosen:
            raise ValueError(f"no log {args.log} on system {sysid} (it has "
                             f"{', '.join(str(e.id) for e in entries)})")
    folder = Path(args.output)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"-o {folder}: cannot make the folder ({exc.strerror or exc})") \
            from None
    results = [_one(args, e, folder, logs, ftp, rate_limit) for e in chosen]
    if args.json:
        print_json({"sysid": sysid, "downloaded": results})
    return 0 if all(r["complete"] for r in results) else 1


def _one(args: argparse.Namespace, entry: LogEntry, folder: Path, logs: LogClient,
         ftp: FtpClient | None, rate_limit: float | None) -> dict[str, Any]:
    from groundstation.link.ftp_client import FtpError
    from groundstation.log_download import LogDownloadError, is_ulog, part_path, resume_offset

    final = folder / entry.file_name
    out: dict[str, Any] = {**entry.as_dict(), "path": str(final)}
    if final.is_file() and final.stat().st_size == entry.size:
        return {**out, "protocol": None, "ftp_failed": None, "resumed_from": None,
                "seconds": 0.0, "complete": True, "note": "already downloaded"}
    start = resume_offset(folder, entry)
    part = part_path(folder, entry)
    use_ftp = ftp is not None and entry.ftp_path is not None and rate_limit is None
    protocol = "ftp" if use_ftp else "log"
    fell_back: str | None = None
    bar = _progress(args, entry, start)
    began = time.monotonic()
    try:
        with part.open("r+b" if start else "wb") as sink:
            sink.seek(start)
            sink.truncate()
            if use_ftp:
                assert ftp is not None and entry.ftp_path is not None
                try:
                    _ftp_download(ftp, entry.ftp_path, sink, start, bar)
                except FtpError as exc:  # busy (one session: QGroundControl's?) or lost
                    fell_back, protocol = str(exc), "log"
                    if not args.quiet:
                        sys.stderr.write(f"aliv logs: FTP {exc}: going on over the log "
                                         "protocol\n")
            if protocol == "log":
                sink.flush()
                logs.download(entry, sink, sink.tell(), progress=bar.update if bar else None,
                              rate_limit=rate_limit)
    except OSError as exc:
        raise ValueError(f"{part}: cannot write ({exc.strerror or exc})") from None
    except LogDownloadError as exc:
        raise LogDownloadError(f"log {entry.id}: {exc} ({part} keeps the "
                               f"{part.stat().st_size} bytes that came: run again to go on)") \
            from None
    finally:
        if bar is not None:
            bar.close()
    seconds = time.monotonic() - began
    size = part.stat().st_size
    complete = size == entry.size and is_ulog(part)
    if complete:
        load_flight(part)  # what aliv info opens (ValueError: one line, exit 2)
        part.replace(final)
    return {**out, "protocol": protocol, "ftp_failed": fell_back, "resumed_from": start or None,
            "seconds": round(seconds, 3), "bytes_per_s": round((size - start) / seconds, 1)
            if seconds > 0 else None, "complete": complete,
            "note": None if complete else f"{size} of {entry.size} bytes"}


def _ftp_download(ftp: FtpClient, path: str, sink: BinaryIO, start: int, bar: Any) -> None:
    done = [start]

    def moved(now: int, _size: int | None) -> None:
        if bar is not None and now > done[0]:
            bar.update(now - done[0])
        done[0] = now

    ftp.read_into(path, sink, start=start, progress=moved)


def _progress(args: argparse.Namespace, entry: LogEntry, start: int) -> Any:
    if args.quiet or args.json:
        return None
    from tqdm import tqdm

    return tqdm(total=entry.size, initial=start, unit="B", unit_scale=True,
                unit_divisor=1024, desc=entry.file_name, file=sys.stderr, leave=True)
