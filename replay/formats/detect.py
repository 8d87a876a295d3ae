"""What a file is, from its first bytes (not its name), and the checks before reading it.

ULog files start with ``ULog\\x01\\x12\\x35``, MCAP files with ``\\x89MCAP0\\r\\n``; anything
else may be a MAVLink tlog (8-byte time stamps and frames, no magic), which its reader tells.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

ULOG_MAGIC = b"ULog\x01\x12\x35"
MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogError(ValueError):
    """A log that cannot be read: one line naming the file and what is wrong."""


def check_file(path: Path | str) -> Path:
    """The path of a readable, non-empty regular file, or LogError saying why not."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise LogError(f"{path}: is a directory, not a log file")
    if not stat.S_ISREG(st.st_mode):
        raise LogError(f"{path}: not a regular file")
    if st.st_size == 0:
        raise LogError(f"{path}: the file is empty")
    if not os.access(path, os.R_OK):
        raise LogError(f"{path}: cannot read (permission denied)")
    return path


def sniff(path: Path) -> str:
    """``"ulog"``, ``"mcap"`` or ``"tlog"`` (the last meaning: no magic, try it as a tlog)."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    return "tlog"
