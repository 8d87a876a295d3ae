"""Which files a batch runs over: globs (``**`` included), folders (walked) and files.

A file named on its own is always taken (a log may have any name). From a glob or a folder,
only files with a log's suffix (:data:`LOG_SUFFIXES`) are taken, so ``flights/**/*`` leaves
the README and the licences out; they are counted as ignored.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

LOG_SUFFIXES = (".ulg", ".ulog", ".tlog", ".mcap")


@dataclass(frozen=True)
class Found:
    #: the logs, absolute, each once, in sorted order
    paths: tuple[str, ...]
    #: files matched by a glob or in a folder that are not logs by their name
    ignored: tuple[str, ...]


def _is_log_name(path: str) -> bool:
    return path.lower().endswith(LOG_SUFFIXES)


def find_logs(patterns: list[str] | tuple[str, ...]) -> Found:
    """The logs ``patterns`` name; ValueError when a pattern matches nothing at all."""
    logs: set[str] = set()
    ignored: set[str] = set()
    for pattern in patterns:
        is_glob = glob.has_magic(pattern)
        matches = sorted(glob.glob(os.path.expanduser(pattern), recursive=True)) if is_glob \
            else [os.path.expanduser(pattern)]
        if not is_glob and not os.path.exists(matches[0]):
            raise ValueError(f"{pattern}: no such file or folder")
        hits = 0
        for match in matches:
            p = Path(match)
            if p.is_dir():
                for root, _, files in os.walk(p):
                    for f in files:
                        full = str(Path(root, f).resolve())
                        (logs if _is_log_name(full) else ignored).add(full)
                        hits += 1
            elif p.is_file():
                full = str(p.resolve())
                (logs if not is_glob or _is_log_name(full) else ignored).add(full)
                hits += 1
        if is_glob and not hits:
            raise ValueError(f"{pattern}: matches no file")
    return Found(tuple(sorted(logs)), tuple(sorted(ignored - logs)))
